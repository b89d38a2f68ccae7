"""The live safety monitor in the OCU, fed real MAVLink: pymavlink-encoded packets through the
fleet in-process, and over UDP to a real ``ocu serve`` read back through ``GET /api/safety``."""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import Bus, PositionHeard
from ocu.config import load_mission
from ocu.demo import free_block, free_udp_ports
from ocu.fleet.fleet import Fleet
from ocu.link.command import command_long
from ocu.link.hub import LinkHub
from ocu.planning.plan import Plan, build_plan
from ocu.planning.waypoint_table import waypoint_table
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.safety import SafetyWatch
from ocu.service.telemetry import STATUS_STREAMS, TelemetryRates
from ocu.store import Database
from sitl import Swarm
from tests.service.ocu_process import OcuProcess, free_udp_port, wait_for

EXAMPLE = Path(__file__).parents[2] / "configs" / "example.toml"
AGENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


def _packets(sysid: int, comp: int, msgs: list[Any]) -> list[bytes]:
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=comp)
    return [m.pack(enc) for m in msgs]


def _vehicle(sysid: int, lat: float, lon: float, alt: float) -> list[bytes]:
    """HEARTBEAT (armed), EXTENDED_SYS_STATE (in air), GLOBAL_POSITION_INT of one autopilot."""
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return _packets(
        sysid,
        1,
        [
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, armed, 4, 4, 3
            ),
            mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_IN_AIR),
            mavlink.MAVLink_global_position_int_message(
                0, int(lat * 1e7), int(lon * 1e7), 0, int(alt * 1e3), 0, 0, 0, 0
            ),
        ],
    )


def _leg(sysid: int, leg_from: int, leg_to: int) -> list[bytes]:
    return _packets(
        sysid,
        AGENT,
        [
            mavlink.MAVLink_named_value_int_message(0, b"LEG_FROM", leg_from),
            mavlink.MAVLink_named_value_int_message(0, b"LEG_TO", leg_to),
            mavlink.MAVLink_named_value_int_message(0, b"LEG_RULE", 2),
        ],
    )


def _latlon(plan: Plan, east: float, north: float) -> tuple[float, float]:
    ll = plan.frame.to_geodetic(np.array([east, north, 0.0]))
    return float(ll[0]), float(ll[1])


class _Feed:
    """A fleet + safety watch decoding real MAVLink bytes, as the OCU's links do."""

    def __init__(self, plan: Plan, db: Path) -> None:
        self.db = Database(db)
        self.events = EventLog(self.db)
        bus = Bus()
        self.fleet = Fleet(lost_after_s=5.0, bus=bus)
        binds = Bindings(self.db, drones=plan.drones, configured={})  # drone g: airframe g + 1
        self.watch = SafetyWatch(plan, self.events, binds)
        bus.subscribe(PositionHeard, self.watch.on_position)
        self.parser = mavlink.MAVLink(None)

    def send(self, packets: list[bytes]) -> None:
        for raw in packets:
            for m in self.parser.parse_buffer(raw) or []:
                self.fleet.handle(m)

    def kinds(self) -> list[tuple[str, str]]:
        return [(e.level, e.kind) for e in self.events.recent() if e.kind != "start"]


@pytest.fixture
def plan() -> Plan:
    return build_plan(load_mission(EXAMPLE))


def test_two_drones_put_close_raise_and_clear_a_separation_alarm(
    plan: Plan, tmp_path: Path
) -> None:
    feed = _Feed(plan, tmp_path / "ocu.sqlite")
    sep = plan.config.separation_m
    feed.send(_vehicle(1, *_latlon(plan, 100.0, 50.0), 30.0))
    feed.send(_vehicle(2, *_latlon(plan, 100.0 + 1.8 * sep, 50.0), 30.0))  # within reach (2x)
    assert feed.kinds() == []
    s = feed.watch.json()
    assert s["airborne"] == 2 and s["current_min"]["sysids"] == [1, 2]
    assert s["current_min"]["distance_m"] == pytest.approx(1.8 * sep, abs=0.05)
    feed.send(_vehicle(2, *_latlon(plan, 100.0 + 0.5 * sep, 50.0), 31.0))
    assert feed.kinds() == [("alarm", "separation")]
    (ev,) = [e for e in feed.events.recent() if e.kind == "separation"]
    assert ev.data is not None and ev.data["drones"] == [0, 1] and ev.data["raised"]
    # measured as placed; the checked value is that less how far drone 1 could have flown
    # since its position (milliseconds here: a busy machine makes it a little more)
    assert ev.data["measured_m"] == pytest.approx(np.hypot(0.5 * sep, 1.0), abs=0.05)
    assert ev.data["value_m"] <= ev.data["measured_m"]
    s = feed.watch.json()
    assert [a["sysids"] for a in s["alarms"]] == [[1, 2]]
    feed.send(_vehicle(2, *_latlon(plan, 100.0 + 1.05 * sep, 50.0), 30.0))  # hysteresis band
    assert len(feed.kinds()) == 1
    feed.send(_vehicle(2, *_latlon(plan, 100.0 + 2 * sep, 50.0), 30.0))
    assert feed.kinds() == [("alarm", "separation"), ("info", "separation")]
    s = feed.watch.json()
    assert s["alarms"] == [] and s["all_time_min"]["distance_m"] < sep


def test_a_drone_off_its_leg_raises_a_corridor_alarm(plan: Plan, tmp_path: Path) -> None:
    feed = _Feed(plan, tmp_path / "ocu.sqlite")
    table = waypoint_table(plan)
    c = plan.cells[0]
    a, b = c.low_point(0), c.high_point(1)
    mid = (a + b) / 2
    side = np.cross(b - a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    on = mid + 0.5 * side
    feed.send(_vehicle(1, *_latlon(plan, float(on[0]), float(on[1])), float(on[2])))
    feed.send(_leg(1, table.low_seq(0), table.high_seq(1)))
    feed.send(_vehicle(1, *_latlon(plan, float(on[0]), float(on[1])), float(on[2])))
    (row,) = feed.watch.json()["cross_track"]
    assert row["drone"] == 0 and row["cross_track_m"] == pytest.approx(0.5, abs=0.02)
    assert feed.kinds() == []
    off = mid + (plan.config.corridor_m + 1.0) * side
    feed.send(_vehicle(1, *_latlon(plan, float(off[0]), float(off[1])), float(off[2])))
    assert feed.kinds() == [("alarm", "corridor")]
    # landing (disarmed, on the ground) forgets the drone and clears its alarm
    disarmed = _packets(
        1,
        1,
        [
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 3, 3
            ),
            mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND),
            mavlink.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0),
        ],
    )
    feed.send(disarmed)
    assert feed.kinds() == [("alarm", "corridor"), ("info", "corridor")]
    assert feed.watch.json()["airborne"] == 0


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[OcuProcess, int]]:
    port = free_udp_port()
    proc = OcuProcess(
        EXAMPLE, tmp_path / "state.sqlite", mavlink=[f"udpin:127.0.0.1:{port}"]
    ).start()
    try:
        yield proc, port
    finally:
        proc.stop()


def test_rest_reports_live_separation_over_udp(served: tuple[OcuProcess, int], plan: Plan) -> None:
    """Two vehicles (pymavlink over real UDP) close together: /api/safety, the event log and
    the drones payload show it."""
    proc, port = served
    links = {
        s: mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=s, source_component=1
        )
        for s in (1, 2)
    }
    sep = plan.config.separation_m
    where = {1: (200.0, 80.0), 2: (200.0 + 0.6 * sep, 80.0)}
    try:

        def tick() -> dict[str, Any]:
            for s, link in links.items():
                for raw in _vehicle(s, *_latlon(plan, *where[s]), 40.0):
                    link.write(raw)
            r = httpx.get(proc.url + "/api/safety", timeout=5.0)
            assert r.status_code == 200
            body: dict[str, Any] = r.json()
            return body

        s = wait_for("a separation alarm", lambda: (b := tick())["alarms"] and b, 15.0)
        (alarm,) = s["alarms"]
        assert alarm["kind"] == "separation" and alarm["drones"] == [0, 1]
        assert alarm["distance_m"] == pytest.approx(0.6 * sep, abs=0.05)
        assert s["current_min"]["distance_m"] == pytest.approx(0.6 * sep, abs=0.05)
        events = httpx.get(proc.url + "/api/events", timeout=5.0).json()
        (ev,) = [e for e in events if e["kind"] == "separation"]
        assert ev["level"] == "alarm" and ev["drone"] == 0

        def both_up() -> bool:  # /api/drones is a snapshot a quarter second old at most
            tick()
            drones = httpx.get(proc.url + "/api/drones", timeout=5.0).json()
            return bool(drones["safety"]["airborne"] == 2)

        wait_for("/api/drones to count both drones airborne", both_up, 15.0)
        where[2] = (200.0 + 3 * sep, 80.0)
        s = wait_for("the alarm to clear", lambda: not (b := tick())["alarms"] and b, 15.0)
        assert s["all_time_min"]["distance_m"] == pytest.approx(0.6 * sep, abs=0.05)
        events = httpx.get(proc.url + "/api/events", timeout=5.0).json()
        assert [e["level"] for e in events if e["kind"] == "separation"] == ["alarm", "info"]
    finally:
        for link in links.values():
            link.close()


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(
            st.integers(1, 4),
            st.one_of(st.just(0), st.integers(-(2**31), 2**31 - 1)),
            st.one_of(st.just(0), st.integers(-(2**31), 2**31 - 1)),
            st.integers(-(2**31), 2**31 - 1),
        ),
        max_size=30,
    )
)
def test_any_position_message_leaves_the_monitor_consistent(
    plan: Plan, tmp_path: Path, fixes: list[tuple[int, int, int, int]]
) -> None:
    """Random GLOBAL_POSITION_INT fields (impossible latitudes, no fix, anything): no error
    reaches the link, and only real fixes are tracked."""
    feed = _Feed(plan, tmp_path / f"fuzz-{len(fixes)}-{abs(hash(tuple(fixes)))}.sqlite")
    handler = _Collect()
    errors = handler.records
    logging.getLogger("ocu.service.safety").addHandler(handler)
    real: set[int] = set()  # airframes that sent at least one real fix
    try:
        for sysid, lat, lon, alt in fixes:
            if abs(lat) <= 900_000_000 and abs(lon) <= 1_800_000_000 and (lat, lon) != (0, 0):
                real.add(sysid)
            msg = mavlink.MAVLink_global_position_int_message(0, lat, lon, 0, alt, 0, 0, 0, 0)
            feed.send(_vehicle(sysid, 0.0, 0.0, 0.0)[:2] + _packets(sysid, 1, [msg]))
    finally:
        logging.getLogger("ocu.service.safety").removeHandler(handler)
    assert errors == []  # the monitor never failed (failures are logged, not raised)
    tracked = {k for k in range(1, 5) if feed.watch.monitor.position(k) is not None}
    assert tracked == real
    for k in tracked:
        assert all(np.isfinite(feed.watch.monitor.position(k) or ()))
    assert feed.watch.json()["airborne"] == len(real)
    feed.db.close()


def test_two_sitl_vehicles_taking_off_side_by_side_raise_a_separation_alarm(
    plan: Plan, tmp_path: Path
) -> None:
    """The flight stand-in, for real: two vehicles homed 3 m apart (separation 5 m) take off
    in GUIDED; the OCU's fleet hears them over UDP and the monitor raises the alarm."""
    (out,) = free_udp_ports(1)
    base = free_block(10)
    homes = [_latlon(plan, 0.0, 30.0), _latlon(plan, 3.0, 30.0)]
    # (a quick EKF start: this is about the monitor, not the autopilot's start-up)
    fast = {"gps_fix_delay": 1.0, "ekf_origin_delay": 1.5, "ekf_delay": 2.0}
    cfg = {"defaults": fast, "vehicle": [{"home": [lat, lon, 0.0]} for lat, lon in homes]}
    feed = _Feed(plan, tmp_path / "ocu.sqlite")
    with Swarm(config=cfg, base_port=base, speedup=5.0, out=[f"127.0.0.1:{out}"]):
        hub = LinkHub([f"udpin:127.0.0.1:{out}"]).start()
        hub.add_listener(feed.fleet.handle)
        rates = TelemetryRates(hub=hub, fleet=feed.fleet, streams=STATUS_STREAMS)

        def fixed() -> bool:  # the telemetry comes because it is asked for, as in the OCU
            rates.tick()
            airframes = feed.fleet.airframes.values()
            return len(airframes) == 2 and all(af.gps_fix >= 3 for af in airframes)

        try:
            wait_for("both vehicles", lambda: len(hub.systems()) >= 2, 10.0)
            wait_for("a 3-D fix on both", fixed, 15.0)
            for sysid in (1, 2):
                guided = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
                assert command_long(hub, sysid, 1, mavlink.MAV_CMD_DO_SET_MODE, guided) == 0
                wait_for(f"{sysid} armed", functools.partial(_arm, hub, feed, sysid), 10.0)
                takeoff = (0, 0, 0, 0, 0, 0, 10.0)
                assert command_long(hub, sysid, 1, mavlink.MAV_CMD_NAV_TAKEOFF, takeoff) == 0
            wait_for("the separation alarm", lambda: ("alarm", "separation") in feed.kinds(), 20.0)
            s = feed.watch.json()
            (alarm,) = s["alarms"]
            assert alarm["drones"] == [0, 1]
            assert alarm["distance_m"] == pytest.approx(3.0, abs=1.0)
        finally:
            hub.close()
    feed.db.close()


def _arm(hub: LinkHub, feed: _Feed, sysid: int) -> bool:
    af = feed.fleet.get(sysid)
    if af is not None and af.armed:
        return True
    command_long(hub, sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), retries=1)
    return False
