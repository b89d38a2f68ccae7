"""The radio link model (sitl/_radio.py) as a ground station sees it over real UDP: latency,
air time shared by the vehicles behind one radio, a queue that drops, loss, duplication,
delivery in order, and the settings from the config, the CLI text and the control channel.

Every bound here is one a busy machine cannot break: a loaded machine only delivers later
and less, so latencies are checked from below and throughput from above."""

from __future__ import annotations

import itertools
import json
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl import Swarm
from sitl._errors import ConfigError
from sitl._radio import RadioModel, parse_radio

HOME = "47.397742,8.545594,488"


class Ground:
    """A raw UDP ground station: one socket, MAVLink 2 in and out, frames timed on arrival."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True

    def send(self, port: int, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))

    def hello(self, port: int) -> None:
        self.send(port, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 4))

    def ask(self, port: int, sysid: int, msgid: int, hz: float) -> None:
        self.send(
            port,
            M.MAVLink_command_long_message(
                sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, 1e6 / hz, 0, 0, 0, 0, 0
            ),
        )

    def collect(self, seconds: float) -> list[tuple[float, Any, int]]:
        """Every message heard for ``seconds``: (arrival, message, bytes on the wire)."""
        out: list[tuple[float, Any, int]] = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                break
            at = time.monotonic()
            for msg in self.parser.parse_buffer(data) or []:
                out.append((at, msg, len(msg.get_msgbuf())))
        return out

    def first(self, msg_type: str, within: float) -> tuple[float, Any] | None:
        end = time.monotonic() + within
        while time.monotonic() < end:
            for at, msg, _ in self.collect(min(0.2, max(0.0, end - time.monotonic()))):
                if msg.get_type() == msg_type:
                    return at, msg
        return None

    def close(self) -> None:
        self.sock.close()


@contextmanager
def swarm(vehicles: int, radio: Any = None, **kw: Any) -> Iterator[Swarm]:
    sw = Swarm(vehicles=vehicles, home=HOME, base_port=0, radio=radio, **kw)
    with sw:
        yield sw


@contextmanager
def ground() -> Iterator[Ground]:
    g = Ground()
    try:
        yield g
    finally:
        g.close()


def _round_trip(sw: Swarm, g: Ground) -> float:
    port = sw.vehicles[0].gcs_port
    g.hello(port)
    assert g.first("HEARTBEAT", 10.0) is not None
    g.collect(0.3)  # what was already on its way
    t0 = time.monotonic()
    g.send(
        port,
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
        ),
    )
    got = g.first("COMMAND_ACK", 10.0)
    assert got is not None, "no answer through the radio"
    return got[0] - t0


def test_latency_delays_both_directions() -> None:
    with swarm(1, "latency_ms=150") as sw, ground() as g:
        rtt = _round_trip(sw, g)
    assert rtt >= 0.3, f"a 150 ms radio answered in {rtt * 1000:.0f} ms: latency not applied"


def test_latency_is_in_simulated_time() -> None:
    """At speedup 10, 1 s of simulated latency takes 0.1 wall seconds each way (the telemetry
    rates are in simulated time too, so a link's budget holds at any speed-up)."""
    with swarm(1, "latency_ms=1000", speedup=10.0) as sw, ground() as g:
        rtt = _round_trip(sw, g)
    assert 0.2 <= rtt < 2.0, f"round trip {rtt:.2f} s for 2 x 1 s simulated at x10"


def test_air_time_is_shared_by_the_vehicles_behind_one_radio_and_its_queue_drops() -> None:
    rate = 1500.0
    with swarm(3, f"bytes_per_s={rate},queue_bytes=600") as sw, ground() as g:
        for v in sw.vehicles:
            g.hello(v.gcs_port)
            g.ask(v.gcs_port, v.sysid, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0)
            g.ask(v.gcs_port, v.sysid, M.MAVLINK_MSG_ID_SYS_STATUS, 50.0)
        g.collect(1.0)  # the queue fills
        t0 = time.monotonic()
        heard = g.collect(3.0)
        wall = time.monotonic() - t0
        (radio,) = sw.radios()
    senders = {msg.get_srcSystem() for _, msg, _ in heard}
    assert senders == {1, 2, 3}, f"every vehicle gets air time, heard {senders}"
    carried = sum(n for _, _, n in heard)
    # at most the air time of the window, plus the queue that was waiting when it opened
    assert carried <= rate * wall + 600 + 280, f"{carried} B in {wall:.2f} s over {rate} B/s"
    assert radio["queue_drops"] > 0, "3 x 100 messages/s cannot fit 1500 B/s: the queue drops"
    assert radio["load"] > 0.5, radio


def test_vehicles_on_radios_of_their_own_do_not_share_air_time() -> None:
    rate = 300.0  # (the stand-in streams at most 20 Hz a message: ~800 B/s from each here)
    with swarm(2, {"bytes_per_s": rate, "per_radio": 1, "queue_bytes": 600}) as sw, ground() as g:
        for v in sw.vehicles:
            g.hello(v.gcs_port)
            g.ask(v.gcs_port, v.sysid, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100.0)
            g.ask(v.gcs_port, v.sysid, M.MAVLINK_MSG_ID_SYS_STATUS, 100.0)
        g.collect(1.0)
        heard = g.collect(2.0)
        radios = sw.radios()
    assert len(radios) == 2
    per = {s: sum(n for _, m, n in heard if m.get_srcSystem() == s) for s in (1, 2)}
    # each carries up to its own rate (from above: a loaded machine carries less), and each
    # is full on its own: one vehicle's traffic does not take the other's air time
    for s, n in per.items():
        assert n <= rate * 2.2 + 600 + 280, (s, n)
    assert all(r["queue_drops"] > 0 and r["load"] > 0.5 for r in radios), radios


def test_a_radio_delivers_in_order_whatever_its_jitter() -> None:
    with swarm(1, "latency_ms=20,jitter_ms=80") as sw, ground() as g:
        v = sw.vehicles[0]
        g.hello(v.gcs_port)
        g.ask(v.gcs_port, 1, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0)
        g.ask(v.gcs_port, 1, M.MAVLINK_MSG_ID_SYS_STATUS, 50.0)
        heard = g.collect(2.0)
    seqs = [m.get_seq() for _, m, _ in heard]
    assert len(seqs) > 40
    steps = [(b - a) % 256 for a, b in itertools.pairwise(seqs)]
    assert all(1 <= s < 128 for s in steps), f"out of order: {seqs}"


def test_loss_and_duplication() -> None:
    with swarm(1, "loss=100") as sw, ground() as g:
        g.hello(sw.vehicles[0].gcs_port)
        assert g.first("HEARTBEAT", 2.5) is None, "a radio losing every packet carried one"
        (radio,) = sw.radios()
        assert radio["lost"] > 0
    with swarm(1, "duplicate=100") as sw, ground() as g:
        g.hello(sw.vehicles[0].gcs_port)
        heard = [m.get_seq() for _, m, _ in g.collect(2.5) if m.get_type() == "HEARTBEAT"]
    assert len(heard) >= 2 and all(heard.count(s) == 2 for s in heard), heard


def test_the_control_channel_changes_a_radio_and_refuses_bad_figures() -> None:
    with swarm(2, control_port=0) as sw, ground() as g:
        port = sw.control_port
        assert port is not None

        def control(**req: Any) -> dict[str, Any]:
            g.sock.sendto(json.dumps(req).encode(), ("127.0.0.1", port))
            g.sock.settimeout(5.0)
            return dict(json.loads(g.sock.recv(65536)))

        before = _round_trip(sw, g)
        reply = control(cmd="radio", latency_ms=200)
        assert reply["ok"] and reply["result"][0]["model"]["latency_ms"] == 200.0
        assert _round_trip(sw, g) >= 0.4 > 0.0 <= before
        bad = control(cmd="radio", latency_ms=-5)
        assert not bad["ok"] and "latency_ms" in bad["error"] and ">= 0" in bad["error"]
        bad = control(cmd="radio", loss=150)
        assert not bad["ok"] and "0..100" in bad["error"]
        bad = control(cmd="radio", bandwidth=5)
        assert not bad["ok"] and "unknown radio setting" in bad["error"]
        assert sw.radios()[0]["model"]["latency_ms"] == 200.0, "a refused change changed it"
        state = control(cmd="state", sysid=2)["result"]
        assert state["radio"]["model"]["latency_ms"] == 200.0
        assert control(cmd="radio", latency_ms=0)["ok"]


def test_config_and_cli_settings_are_checked() -> None:
    plan = parse_radio({"latency_ms": 20, "bytes_per_s": 7200, "per_radio": 50})
    assert plan.model.bytes_per_s == 7200.0 and plan.radios(100) == 2 and plan.radio_of(99) == 1
    assert parse_radio("latency_ms=20, jitter_ms=5").model.jitter_ms == 5.0
    for bad, words in (
        ({"latency": 20}, "unknown radio setting"),
        ({"per_radio": -1}, "per_radio"),
        ("latency_ms", "KEY=VALUE"),
        ("latency_ms=fast", "must be a number"),
        ({"queue_bytes": 10}, "one MAVLink frame"),
    ):
        with pytest.raises(ConfigError, match=words):
            parse_radio(bad)
    with pytest.raises(ConfigError, match=r"config \[radio\]"):
        Swarm(vehicles=1, home=HOME, base_port=0, config={"radio": {"jitter": 1}})
    assert not RadioModel().active, "the default model must stay loopback-fast"
