"""The OCU asks every autopilot for the telemetry it needs (ArduCopter streams nothing until a
ground station asks), again when a stream stops, and backs off while it does not come.
In-process over real UDP: a real link hub and fleet, an autopilot played by a pymavlink socket."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.telemetry import (
    AGENT,
    ASK_EVERY_S,
    ASK_MAX_S,
    STALE_S,
    STATUS_STREAMS,
    STATUS_WANTS,
    TelemetryRates,
)
from tests.service.ocu_process import free_udp_port, wait_for


class Rig:
    def __init__(self) -> None:
        self.clock = [1000.0]
        self.port = port = free_udp_port()
        self.hub = LinkHub([f"udpin:127.0.0.1:{port}"]).start()
        self.fleet = Fleet(lost_after_s=1e9, clock=lambda: self.clock[0])
        self.hub.add_listener(self.fleet.handle)
        self.rates = TelemetryRates(
            hub=self.hub, fleet=self.fleet, streams=STATUS_STREAMS, clock=lambda: self.clock[0]
        )
        self.vehicle: Any = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=3)
        self.vehicle.mav = mavlink.MAVLink(self.vehicle, srcSystem=3, srcComponent=1)

    def asks(self) -> dict[int, float]:
        """Every SET_MESSAGE_INTERVAL the vehicle got since the last call: msgid -> interval."""
        out: dict[int, float] = {}
        while m := self.vehicle.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.3):
            assert m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and m.target_system == 3
            assert m.target_component == mavlink.MAV_COMP_ID_AUTOPILOT1
            out[int(m.param1)] = m.param2
        return out

    def position(self) -> None:
        self.vehicle.mav.global_position_int_send(1, -353632610, 1491652300, 584000, 0, 0, 0, 0, 0)
        wait_for("the position", lambda: self.fleet.get(3).lat is not None, 5.0)  # type: ignore[union-attr]


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    r.vehicle.mav.heartbeat_send(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3, 3
    )
    wait_for("the autopilot heard", lambda: r.fleet.get(3), 5.0)
    try:
        yield r
    finally:
        r.vehicle.close()
        r.hub.close()


def test_every_stream_is_asked_for_at_its_rate(rig: Rig) -> None:
    assert rig.rates.tick() == len(STATUS_STREAMS)
    asked = rig.asks()
    assert asked == {m: round(iv * 1e6) for m, iv in STATUS_STREAMS.items()}
    assert asked[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] <= 250_000  # the monitor's 4 Hz
    assert rig.rates.tick() == 0  # asked just now: not again at once


def test_a_stream_that_comes_is_left_alone_and_asked_again_when_it_stops(rig: Rig) -> None:
    rig.rates.tick()
    rig.asks()
    rig.clock[0] += ASK_EVERY_S
    rig.position()
    rig.rates.tick()
    again = rig.asks()
    assert mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT not in again  # it comes: not asked
    assert mavlink.MAVLINK_MSG_ID_SYS_STATUS in again  # it does not: asked again
    rig.clock[0] += STALE_S + 0.1  # positions stop (the autopilot rebooted, say)
    rig.rates.tick()
    assert mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in rig.asks()


def test_a_stream_that_never_comes_is_asked_for_less_and_less_often(rig: Rig) -> None:
    """An autopilot without a battery monitor never sends BATTERY_STATUS: the requests back off
    (doubling) up to ASK_MAX_S instead of crowding the radio every few seconds."""
    times = []
    for _ in range(int(4 * ASK_MAX_S)):
        if rig.rates.tick():
            times.append(rig.clock[0])
        rig.clock[0] += 1.0
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert gaps[0] == pytest.approx(ASK_EVERY_S, abs=1.0)
    assert all(b >= a for a, b in itertools.pairwise(gaps))  # never more often
    assert max(gaps) == pytest.approx(ASK_MAX_S, abs=1.0)


def test_an_agent_whose_report_was_never_heard_is_asked_for_it_once_it_is(rig: Rig) -> None:
    """Agents send their report's values when they change: an OCU that restarts (or meets an
    agent) asks for the whole report, until it has heard the agent's SWARM_ID."""
    rates = TelemetryRates(
        hub=rig.hub, fleet=rig.fleet, streams=STATUS_STREAMS, wants=STATUS_WANTS,
        clock=lambda: rig.clock[0],
    )  # fmt: skip
    agent: Any = mavutil.mavlink_connection(f"udpout:127.0.0.1:{rig.port}", source_system=3)
    agent.mav = mavlink.MAVLink(agent, srcSystem=3, srcComponent=AGENT)
    try:
        agent.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 3, 3)
        wait_for("the agent heard", lambda: rig.fleet.get(3).agent.last_seen > 0, 5.0)  # type: ignore[union-attr]

        def asked() -> bool:
            rates.tick()  # (the streams' asks come to this socket too: the last one heard)
            while m := agent.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.5):
                if m.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                    return bool(m.target_component == AGENT)
            return False

        assert asked(), "the agent was not asked for its report"
        agent.mav.named_value_int_send(0, b"SWARM_ID", -1)  # (a spare: no ID yet, but heard)
        wait_for("its report heard", lambda: rig.fleet.get(3).agent.identified > 0, 5.0)  # type: ignore[union-attr]
        rig.clock[0] += ASK_MAX_S
        assert not asked(), "asked again after its report was heard"
    finally:
        agent.close()
