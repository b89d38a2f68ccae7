"""A pymavlink ground station flies a vehicle of a real ``python -m sitl`` process."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from sitl_helpers import FAST_START, HOME, Gcs, M, SitlProcess, fast_config, sitl_process

GUIDED, LAND, RTL, LOITER, AUTO = 4, 9, 6, 5, 3
SPEEDUP = 10.0


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    # vehicle 0 starts up slowly (no GPS fix for 40 s) so the "refused before" checks have time
    slow = {k: 40.0 for k in FAST_START}
    cfg = fast_config(tmp_path_factory.mktemp("cfg") / "swarm.json", [slow])
    args = ["--vehicles", "4", "--home", HOME, "--base-port", "0", "--speedup", str(SPEEDUP)]
    with sitl_process(*args, "--config", str(cfg), "--control-port", "0", vehicles=4) as p:
        yield p


def _dist_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    dn = (lat2 - lat1) * 111_320.0
    de = (lon2 - lon1) * 111_320.0 * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


def test_identifies_as_arducopter_and_refuses_to_arm_before_the_ekf(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(1))
    try:
        hb = gcs.recv("HEARTBEAT", src=1, src_comp=1)
        assert hb is not None
        assert hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.custom_mode == 0  # STABILIZE at boot
        assert hb.get_header().mlen >= 0 and gcs.m.mavlink20()  # MAVLink 2 framing
        gps = gcs.recv("GPS_RAW_INT", src=1)
        assert gps.fix_type < 3
        pos = gcs.position(1)
        assert pos.lat == 0 and pos.lon == 0
        # disarmed, ArduCopter takes any mode; arming is where it refuses
        assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        texts = [t.text for t in gcs.history("STATUSTEXT", src=1)]
        assert "Arm: AHRS: waiting for home" in texts
        hb = gcs.recv("HEARTBEAT", src=1, src_comp=1)
        assert hb.custom_mode == GUIDED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert gcs.set_mode(1, 0) == M.MAV_RESULT_ACCEPTED
        # unknown modes and unsupported commands get honest answers
        assert gcs.set_mode(1, 99) == M.MAV_RESULT_FAILED
        assert gcs.command(1, 31000) == M.MAV_RESULT_UNSUPPORTED  # MAV_CMD_USER_1
    finally:
        gcs.close()


def test_guided_arm_takeoff_fly_straight_and_land(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(2))
    try:
        assert gcs.wait_ready(2) is not None
        pos = gcs.recv("GLOBAL_POSITION_INT", src=2, cond=lambda p: p.lat != 0)
        lat0, lon0 = pos.lat / 1e7, pos.lon / 1e7
        # takeoff is refused unless GUIDED and armed
        assert gcs.command(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_FAILED
        assert gcs.set_mode(2, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert gcs.wait_mode(2, GUIDED) is not None
        assert gcs.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        hb = gcs.recv("HEARTBEAT", src=2, src_comp=1, cond=lambda h: h.base_mode & 128)
        assert hb is not None
        assert gcs.command(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_ACCEPTED
        # a second takeoff while flying is refused
        p = gcs.recv(
            "GLOBAL_POSITION_INT", src=2, timeout=10, cond=lambda p: p.relative_alt > 9_800
        )
        assert p is not None
        assert abs(p.lat / 1e7 - lat0) < 1e-6 and abs(p.lon / 1e7 - lon0) < 1e-6  # vertical
        assert gcs.command(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20) == M.MAV_RESULT_FAILED
        ext = gcs.recv("EXTENDED_SYS_STATE", src=2, cond=lambda e: e.landed_state == 2)
        assert ext is not None  # IN_AIR

        # fly 80 m north-east at 20 m relative with a position-only target
        tlat, tlon = lat0 + 80 / 111_320.0, lon0 + 60 / (111_320.0 * math.cos(math.radians(lat0)))
        gcs.mav.set_position_target_global_int_send(
            0,
            2,
            1,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            0b0000_1101_1111_1000,
            round(tlat * 1e7),
            round(tlon * 1e7),
            20.0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        worst_xtrack = 0.0
        speeds = []
        reached = None
        for _ in range(400):
            p = gcs.position(2)
            assert p is not None
            along_n = (p.lat / 1e7 - lat0) * 111_320.0
            along_e = (p.lon / 1e7 - lon0) * 111_320.0 * math.cos(math.radians(lat0))
            # cross-track distance from the straight line start -> target (plan view)
            worst_xtrack = max(worst_xtrack, abs(along_n * 60 - along_e * 80) / 100.0)
            speeds.append(math.hypot(p.vx, p.vy) / 100.0)
            if (
                _dist_m(p.lat / 1e7, p.lon / 1e7, tlat, tlon) < 0.5
                and abs(p.relative_alt - 20_000) < 300
            ):
                reached = p
                break
        assert reached is not None, "never reached the target"
        assert worst_xtrack < 0.5
        # WPNAV_SPEED 10 m/s is the reference's limit; the position controller overshoots it
        # by a few per cent while it catches up the lag the drag built during the acceleration
        assert max(speeds) <= 10.0 * 1.03
        assert max(speeds) > 8.0  # and it really cruised

        assert gcs.command(2, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        hb = gcs.recv(
            "HEARTBEAT",
            src=2,
            src_comp=1,
            timeout=15,
            cond=lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
        )
        assert hb is not None and hb.custom_mode == LAND  # auto-disarmed on touchdown
        p = gcs.position(2)
        assert abs(p.relative_alt) < 100
        # LAND brakes to its stopping point (it was still moving at the 0.5 m arrival) ...
        assert _dist_m(p.lat / 1e7, p.lon / 1e7, tlat, tlon) < 2.0
        # ... and comes straight down from there
        descent = [
            q
            for q in gcs.history("GLOBAL_POSITION_INT", src=2)
            if q.time_boot_ms > reached.time_boot_ms and q.relative_alt < 15_000
        ]
        assert len(descent) > 20
        drift = max(_dist_m(q.lat / 1e7, q.lon / 1e7, p.lat / 1e7, p.lon / 1e7) for q in descent)
        assert drift < 0.3
        ext = gcs.recv("EXTENDED_SYS_STATE", src=2, cond=lambda e: e.landed_state == 1)
        assert ext is not None
    finally:
        gcs.close()


def test_reposition_rtl_and_disarm_rules(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(3))
    try:
        assert gcs.wait_ready(3) is not None
        home = gcs.recv("HOME_POSITION", src=3, timeout=5)
        assert home is not None
        assert gcs.set_mode(3, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(3, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == M.MAV_RESULT_ACCEPTED
        assert (
            gcs.recv(
                "GLOBAL_POSITION_INT", src=3, timeout=10, cond=lambda p: p.relative_alt > 4_800
            )
            is not None
        )
        # disarming in the air is refused without the force magic
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_FAILED
        lat, lon = home.latitude + 300, home.longitude  # ~33 m north
        nan = float("nan")
        # ArduPilot rejects a NaN altitude in DO_REPOSITION
        assert (
            gcs.command_int(
                3,
                M.MAV_CMD_DO_REPOSITION,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                [-1, 1, 0, 0],
                lat,
                lon,
                nan,
            )
            == M.MAV_RESULT_DENIED
        )
        assert (
            gcs.command_int(
                3,
                M.MAV_CMD_DO_REPOSITION,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                [-1, 1, 0, 0],
                lat,
                lon,
                12.0,
            )
            == M.MAV_RESULT_ACCEPTED
        )
        p = gcs.recv(
            "GLOBAL_POSITION_INT",
            src=3,
            timeout=15,
            cond=lambda p: abs(p.lat - lat) < 10 and abs(p.relative_alt - 12_000) < 200,
        )
        assert p is not None
        assert gcs.command(3, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
        assert gcs.wait_mode(3, RTL) is not None
        # RTL climbs to RTL_ALT (15 m) before coming home
        assert (
            gcs.recv(
                "GLOBAL_POSITION_INT", src=3, timeout=10, cond=lambda p: p.relative_alt > 14_500
            )
            is not None
        )
        hb = gcs.recv(
            "HEARTBEAT",
            src=3,
            src_comp=1,
            timeout=30,
            cond=lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
        )
        assert hb is not None
        p = gcs.position(3)
        assert abs(p.lat - home.latitude) < 20 and abs(p.lon - home.longitude) < 20
    finally:
        gcs.close()


def test_arm_without_takeoff_auto_disarms(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(4))
    try:
        assert gcs.wait_ready(4) is not None
        assert gcs.set_mode(4, LOITER) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        # DISARM_DELAY is 10 simulated seconds: 1 s of wall time at x10
        armed = gcs.recv("HEARTBEAT", src=4, src_comp=1, cond=lambda h: h.base_mode & 128)
        assert armed is not None
        hb = gcs.recv(
            "HEARTBEAT",
            src=4,
            src_comp=1,
            timeout=4,
            cond=lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
        )
        assert hb is not None
        # arming in a mode that does not allow it is refused
        assert gcs.set_mode(4, RTL) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        assert any(t.text == "Arm: RTL mode not armable" for t in gcs.history("STATUSTEXT"))
    finally:
        gcs.close()


def test_sigterm_exits_cleanly(tmp_path: Path) -> None:
    with sitl_process("--vehicles", "1", "--home", HOME, "--base-port", "0", vehicles=1) as p:
        pass
    assert p.proc.returncode == 0
    assert "Traceback" not in p.log.read_text()
