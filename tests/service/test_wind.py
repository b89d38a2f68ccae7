"""The wind limit in the air: a real ``ocu serve`` asks a real stand-in vehicle for its wind
estimate (WIND), alarms above the mission's wind_limit_mps, holds launches (409 with the
reason) and clears once the wind drops; with wind_action "return" it sends the drones home."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.demo import free_block
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.events import EventLog
from ocu.service.wind import WindWatch
from ocu.store import Database
from sitl import Swarm
from tests.service.ocu_process import OcuProcess, free_udp_port, wait_for

EXAMPLE = Path(__file__).parents[2] / "configs" / "example.toml"
SPEEDUP = 5.0


def _mission(tmp: Path, *, limit: float, action: str) -> Path:
    text = EXAMPLE.read_text(encoding="utf-8").replace(
        "[mission]\n", f'[mission]\nwind_limit_mps = {limit}\nwind_action = "{action}"\n', 1
    )
    path = tmp / "mission.toml"
    path.write_text(text + f"\n[service]\ntime_scale = {SPEEDUP}\n", encoding="utf-8")
    return path


def _wind_events(ocu: OcuProcess) -> list[dict[str, Any]]:
    events = httpx.get(ocu.url + "/api/events?after=0&limit=500").json()
    return [e for e in events if e["kind"] == "wind"]


def _take_off(gcs: Any, ocu: OcuProcess) -> None:
    """GUIDED, arm (once the fix is there) and climb to 10 m, as any ground station would."""

    def armed() -> bool:
        drones = httpx.get(ocu.url + "/api/drones").json()["airframes"]
        if drones and drones[0]["armed"]:
            return True
        gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
        gcs.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        return False

    wait_for("the vehicle armed in GUIDED", armed, 30.0, period=0.5)
    gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10.0)


def test_wind_above_the_limit_alarms_holds_launches_and_clears(tmp_path: Path) -> None:
    port = free_udp_port()
    ocu = OcuProcess(
        _mission(tmp_path, limit=6.0, action="hold"), tmp_path / "ocu.sqlite",
        mavlink=[f"udpin:127.0.0.1:{port}"],
    ).start()  # fmt: skip
    base = free_block(2)
    cfg = {"vehicle": [{"home": [40.0, -74.0, 0.0], "wind_speed": 9.0, "wind_dir": 270.0}]}
    try:
        with Swarm(config=cfg, base_port=base, speedup=SPEEDUP, out=[f"127.0.0.1:{port}"]):
            gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{base}", source_system=250)
            gcs.mav = mavlink.MAVLink(gcs, srcSystem=250, srcComponent=190)
            # ArduCopter estimates wind only with EKF3 drag fusion configured, and in flight
            for name in (b"EK3_DRAG_BCOEF_X", b"EK3_DRAG_BCOEF_Y"):
                gcs.mav.param_set_send(1, 1, name, 40.0, mavlink.MAV_PARAM_TYPE_REAL32)
            _take_off(gcs, ocu)
            # nobody else asks this vehicle for WIND: it comes because the OCU asked for it
            raised = wait_for(
                "the wind alarm", lambda: [e for e in _wind_events(ocu) if e["level"] == "alarm"],
                60.0,
            )  # fmt: skip
            assert "above the mission's 6 m/s limit: launches held" in raised[0]["message"]
            assert raised[0]["sysid"] == 1
            wind = httpx.get(ocu.url + "/api/safety").json()["wind"]
            assert wind["limit_mps"] == 6.0 and wind["alarm"]["sysid"] == 1
            assert 6.0 < wind["airframes"][0]["wind_mps"] <= 9.5
            assert abs(wind["airframes"][0]["from_deg"] - 270.0) < 15.0
            drones = httpx.get(ocu.url + "/api/drones").json()["airframes"]
            assert drones[0]["wind_mps"] > 6.0
            r = httpx.post(ocu.url + "/api/commands/launch", json={}, headers=ocu.auth())
            assert r.status_code == 409 and "launches held" in r.json()["detail"], r.text
            # the wind drops (the simulator's parameter, as ArduCopter SITL's SIM_WIND_SPD)
            gcs.mav.param_set_send(1, 1, b"SIM_WIND_SPD", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
            wait_for(
                "the wind alarm to clear",
                lambda: [e for e in _wind_events(ocu) if e["level"] == "info"], 60.0,
            )  # fmt: skip
            gcs.close()
            assert httpx.get(ocu.url + "/api/safety").json()["wind"]["alarm"] is None
            assert len([e for e in _wind_events(ocu) if e["level"] == "alarm"]) == 1
    finally:
        ocu.stop()


def test_wind_action_return_sends_every_drone_home_once(tmp_path: Path) -> None:
    """In-process, over real UDP: an autopilot (a pymavlink socket) that reports more and more
    wind to a real link hub and fleet: the watch asks it for WIND, and on the rise of the alarm
    sends the drones home once; launches stay held."""
    clock = [1000.0]
    port = free_udp_port()
    hub = LinkHub([f"udpin:127.0.0.1:{port}"]).start()
    fleet = Fleet(lost_after_s=60.0, clock=lambda: clock[0])
    hub.add_listener(fleet.handle)
    db = Database(tmp_path / "ocu.sqlite")
    returned: list[float] = []
    watch = WindWatch(
        hub=hub, fleet=fleet, events=EventLog(db), limit_mps=8.0, action="return",
        drone_of=lambda s: s - 1, return_all=lambda: returned.append(clock[0]),
        clock=lambda: clock[0],
    )  # fmt: skip
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=3)
    vehicle.mav = mavlink.MAVLink(vehicle, srcSystem=3, srcComponent=1)

    def report(speed: float) -> None:
        vehicle.mav.wind_send(90.0, speed, 0.0)
        wait_for("the wind report", lambda: (fleet.get(3) or Any).wind_mps == speed, 5.0)

    try:
        vehicle.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4, 3
        )
        wait_for("the autopilot heard", lambda: fleet.get(3), 5.0)
        watch.tick()  # no estimate from it yet: the watch asks for one
        asked = vehicle.recv_match(type="COMMAND_LONG", blocking=True, timeout=5)
        assert asked is not None and asked.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        assert asked.param1 == mavlink.MAVLINK_MSG_ID_WIND and asked.target_system == 3
        report(4.0)
        watch.tick()
        assert not returned and watch.held() is None
        for speed in (9.0, 10.0, 9.5):
            clock[0] += 1.0
            report(speed)
            watch.tick()
        assert returned == [1001.0]  # once, when the alarm rose
        assert "estimates 10.0 m/s" in str(watch.held())  # the strongest while it stands
        texts = [e.message for e in db.events(limit=10) if e.kind == "wind"]
        assert any("every flying drone sent home" in t for t in texts)
    finally:
        vehicle.close()
        hub.close()
        db.close()


def test_wind_alarm_clears_after_the_vehicles_mission_seconds_not_the_configured_speedup(
    tmp_path: Path,
) -> None:
    """The service was asked for x10 and its vehicles fly x5: the alarm clears after CLEAR_S of
    the vehicles' mission seconds (2 wall s here), not after CLEAR_S / 10 wall seconds. Over
    real UDP, with the vehicle's clock in its position messages (as the mission clock reads
    it)."""
    from ocu.service.wind import CLEAR_S

    clock = [1000.0]
    port = free_udp_port()
    hub = LinkHub([f"udpin:127.0.0.1:{port}"]).start()
    fleet = Fleet(lost_after_s=600.0, clock=lambda: clock[0])
    fleet.mission_clock.scale = 10.0  # what the service was asked for
    hub.add_listener(fleet.handle)
    db = Database(tmp_path / "ocu.sqlite")
    watch = WindWatch(
        hub=hub, fleet=fleet, events=EventLog(db), limit_mps=8.0, action="hold",
        drone_of=lambda s: s - 1, return_all=lambda: None, clock=lambda: clock[0],
    )  # fmt: skip
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=3)
    vehicle.mav = mavlink.MAVLink(vehicle, srcSystem=3, srcComponent=1)
    boot_wall = clock[0]

    def step(wall_s: float, wind: float) -> None:
        """``wall_s`` of wall time in half seconds, the vehicle's clock at x5, then its wind."""
        for _ in range(round(wall_s / 0.5)):
            clock[0] += 0.5
            boot_ms = round(5000.0 * (clock[0] - boot_wall))
            vehicle.mav.global_position_int_send(boot_ms, 400000000, -740000000, 0, 0, 0, 0, 0, 0)
            wait_for("the position heard", lambda: (fleet.get(3) or Any).last_seen == clock[0], 5.0)
        vehicle.mav.wind_send(90.0, wind, 0.0)
        wait_for("the wind report", lambda: (fleet.get(3) or Any).wind_mps == wind, 5.0)
        watch.tick()

    try:
        vehicle.mav.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4, 3
        )
        wait_for("the autopilot heard", lambda: fleet.get(3), 5.0)
        step(20.0, 4.0)  # 20 wall s: the clock has measured the vehicles' x5
        assert fleet.mission_clock.measured and abs(fleet.mission_clock.rate - 5.0) < 0.1
        step(0.5, 9.0)
        assert watch.held() is not None
        step(0.5, 4.0)  # calm from here
        step(1.0, 4.0)  # 1 wall s: CLEAR_S / 10 of the configured speedup, 5 mission s flown
        assert watch.held() is not None, "cleared on the configured speedup, not the flown one"
        step(1.5, 4.0)  # 12.5 mission s calm
        assert watch.held() is None
        texts = [e.message for e in db.events(limit=10) if e.kind == "wind"]
        assert any(f"for {CLEAR_S:g} s (cleared)" in t for t in texts)
    finally:
        vehicle.close()
        hub.close()
        db.close()
