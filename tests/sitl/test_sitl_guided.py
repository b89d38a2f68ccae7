"""GUIDED position+velocity targets and the WIND message, over real UDP sockets.

Targets are streamed on the vehicle's own (simulated) clock: each GLOBAL_POSITION_INT's
``time_boot_ms`` says when to aim, so the test does not depend on wall-clock pacing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from sitl_helpers import FAST_START, Gcs, M

from sitl import Swarm, VehicleConfig

SPEEDUP = 4.0
GUIDED = 4
HOME = (47.3977, 8.5456, 488.0)
POSVEL_MASK = 0x0DC0  # position + velocity; no acceleration, yaw or yaw rate
M_PER_DEG = 111_320.0


@pytest.fixture(scope="module")
def swarm() -> Iterator[Swarm]:
    configs = [
        VehicleConfig(sysid=1, home=HOME, **FAST_START),
        VehicleConfig(sysid=2, home=(47.3980, 8.5460, 490.0), wind_speed=5.0, wind_dir=90.0,
                      **FAST_START),
        VehicleConfig(sysid=3, home=(47.3983, 8.5464, 490.0), wind_speed=4.0, wind_dir=225.0,
                      **FAST_START),
        VehicleConfig(sysid=4, home=(47.3986, 8.5468, 490.0), **FAST_START),
    ]  # fmt: skip
    with Swarm(vehicle_configs=configs, base_port=0, speedup=SPEEDUP) as s:
        yield s


def _ne(lat0: float, lon0: float, lat: float, lon: float) -> tuple[float, float]:
    return (lat - lat0) * M_PER_DEG, (lon - lon0) * M_PER_DEG * math.cos(math.radians(lat0))


def _take_off(gcs: Gcs, sysid: int, alt: float) -> None:
    assert gcs.wait_ready(sysid) is not None
    assert gcs.set_mode(sysid, GUIDED) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    takeoff = gcs.command(sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
    assert takeoff == M.MAV_RESULT_ACCEPTED
    top = gcs.recv(
        "GLOBAL_POSITION_INT", src=sysid, timeout=20,
        cond=lambda p: p.relative_alt > (alt - 0.2) * 1000,
    )  # fmt: skip
    assert top is not None


def test_posvel_targets_are_tracked_and_stop_after_guid_timeout(swarm: Swarm) -> None:
    gcs = Gcs(swarm.vehicles[0].gcs_port)
    try:
        _take_off(gcs, 1, 20.0)
        gcs.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 4.0, M.MAV_PARAM_TYPE_REAL32)
        echo = gcs.recv("PARAM_VALUE", src=1, cond=lambda p: p.param_id == "GUID_TIMEOUT")
        assert echo is not None and echo.param_value == pytest.approx(4.0)
        gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000) == 0  # 10 Hz
        first = gcs.position(1)
        t0, lat0, lon0 = first.time_boot_ms / 1000.0, first.lat / 1e7, first.lon / 1e7
        vn, ve = 3.0, 4.0  # 5 m/s to the north-east, level, at 20 m

        def target(t: float) -> tuple[float, float]:
            return vn * (t - t0), ve * (t - t0)

        errors: list[float] = []
        last_sent = t0
        deadline = time.monotonic() + 60
        while last_sent < t0 + 25.0:
            assert time.monotonic() < deadline
            p = gcs.position(1)
            assert p is not None
            t = p.time_boot_ms / 1000.0
            n, e = _ne(lat0, lon0, p.lat / 1e7, p.lon / 1e7)
            tn, te = target(t)
            if t > t0 + 10.0:
                errors.append(math.hypot(n - tn, e - te) + abs(p.relative_alt / 1000 - 20.0))
            lat = lat0 + tn / M_PER_DEG
            lon = lon0 + te / (M_PER_DEG * math.cos(math.radians(lat0)))
            gcs.mav.set_position_target_global_int_send(
                0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSVEL_MASK,
                round(lat * 1e7), round(lon * 1e7), 20.0, vn, ve, 0.0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            last_sent = t
        assert errors and max(errors) < 0.5  # tracked the moving target
        # no more targets: the last one keeps advancing for GUID_TIMEOUT (4 s), then holds
        held_n, held_e = target(last_sent + 4.0)
        speeds = []
        while not speeds or speeds[-1][0] < last_sent + 3.5:
            p = gcs.position(1)
            assert p is not None
            speeds.append((p.time_boot_ms / 1000.0, math.hypot(p.vx, p.vy) / 100))
        assert max(v for t, v in speeds if t > last_sent + 2.0) > 4.5  # still going
        still = gcs.recv(
            "GLOBAL_POSITION_INT", src=1, timeout=20,
            cond=lambda p: p.time_boot_ms / 1000.0 > last_sent + 16.0,
        )  # fmt: skip
        assert still is not None
        assert math.hypot(still.vx, still.vy) < 10  # below 0.1 m/s
        n, e = _ne(lat0, lon0, still.lat / 1e7, still.lon / 1e7)
        assert math.hypot(n - held_n, e - held_e) < 0.5
    finally:
        gcs.close()


def test_guided_position_targets_use_position_control_unless_guid_options_say_wpnav(
    swarm: Swarm,
) -> None:
    """Real ArduCopter 4.5.5 shapes a GUIDED position target's horizontal and vertical motion
    apart, so a climbing leg bows (1.4 m on the bench legs); GUID_OPTIONS bit 6 flies it as
    a waypoint leg: an S-curve along the straight line."""
    gcs = Gcs(swarm.vehicles[3].gcs_port)
    try:
        _take_off(gcs, 4, 20.0)
        gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        assert gcs.command(4, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 100_000) == 0
        p = gcs.position(4)
        lat0, lon0 = p.lat / 1e7, p.lon / 1e7

        def fly(start: tuple[float, float, float], goal: tuple[float, float, float]) -> float:
            lat = lat0 + goal[0] / M_PER_DEG
            gcs.mav.set_position_target_global_int_send(
                0, 4, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0x0DF8, round(lat * 1e7),
                round(lon0 * 1e7), goal[2], 0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            a, b = np.array(start), np.array(goal)
            u = (b - a) / np.linalg.norm(b - a)
            worst = 0.0
            deadline = time.monotonic() + 40
            while time.monotonic() < deadline:
                q = gcs.position(4)
                n, e = _ne(lat0, lon0, q.lat / 1e7, q.lon / 1e7)
                r = np.array([n, e, q.relative_alt / 1000.0]) - a
                worst = max(worst, float(np.linalg.norm(r - (r @ u) * u)))
                if np.linalg.norm(r + a - b) < 0.5:
                    return worst
            raise AssertionError("never arrived")

        assert fly((0.0, 0.0, 20.0), (150.0, 0.0, 70.0)) > 0.6  # bowed
        _param(gcs, 4, "GUID_OPTIONS", 64.0)
        assert fly((150.0, 0.0, 70.0), (0.0, 0.0, 20.0)) < 0.3  # straight
    finally:
        gcs.close()


def test_position_only_mask_bits_follow_arducopter(swarm: Swarm) -> None:
    """A velocity-only target is flown (from the current target); an acceleration-only one
    is not simulated and changes nothing."""
    gcs = Gcs(swarm.vehicles[0].gcs_port)
    try:
        here = gcs.position(1)
        assert here is not None and here.relative_alt > 15_000
        vel_only = 0x0DC7  # position ignored, velocity used
        gcs.mav.set_position_target_global_int_send(
            0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, vel_only, 0, 0, 0, -2.0, 0.0, 0.0,
            0, 0, 0, 0, 0,
        )  # fmt: skip
        south = gcs.recv("GLOBAL_POSITION_INT", src=1, timeout=10, cond=lambda p: p.vx < -150)
        assert south is not None  # flying south at 2 m/s
        stopped = gcs.recv(
            "GLOBAL_POSITION_INT", src=1, timeout=20,
            cond=lambda p: p.time_boot_ms > south.time_boot_ms + 12_000,
        )  # fmt: skip
        assert stopped is not None and abs(stopped.vx) < 10  # GUID_TIMEOUT stopped it
    finally:
        gcs.close()


def _param(gcs: Gcs, sysid: int, name: str, value: float) -> None:
    gcs.mav.param_set_send(sysid, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.recv("PARAM_VALUE", src=sysid, cond=lambda p: p.param_id == name)
    assert echo is not None and echo.param_value == pytest.approx(value)


def test_wind_is_sent_only_when_asked_and_estimated_only_with_drag_fusion(swarm: Swarm) -> None:
    """As ArduCopter 4.5.5 SITL does: WIND only when asked; with the default EKF3 parameters
    the estimate is zero (0 m/s "from" -180°); with a drag model it learns the wind in flight."""
    gcs = Gcs(swarm.vehicles[1].gcs_port)
    try:
        assert gcs.wait_gps(2) is not None
        gcs.ask(2, "GLOBAL_POSITION_INT")
        end = time.monotonic() + 8.0 / SPEEDUP  # 8 simulated seconds of other streams
        while time.monotonic() < end:
            gcs.recv(timeout=0.1)
        assert not gcs.history("WIND", src=2) and gcs.history("GLOBAL_POSITION_INT", src=2)
        wind = M.MAVLINK_MSG_ID_WIND
        assert gcs.command(2, M.MAV_CMD_SET_MESSAGE_INTERVAL, wind, 200_000) == 0
        msg = gcs.recv("WIND", src=2, timeout=5)
        assert msg is not None and msg.speed == 0.0 and msg.direction == -180.0
        _param(gcs, 2, "EK3_DRAG_BCOEF_X", 20.0)
        _param(gcs, 2, "EK3_DRAG_BCOEF_Y", 20.0)
        first = gcs.recv("WIND", src=2, timeout=5)
        assert first is not None and first.speed == 0.0  # not learned on the ground
        _take_off(gcs, 2, 10.0)
        msg = gcs.recv("WIND", src=2, timeout=30, cond=lambda w: abs(w.speed - 5.0) < 0.05)
        assert msg is not None  # the estimate converged to the configured wind ...
        assert msg.direction == pytest.approx(90.0, abs=1.0)  # ... blowing from the east
        assert msg.speed_z == 0.0
        assert gcs.command(2, M.MAV_CMD_SET_MESSAGE_INTERVAL, wind, -1) == 0
    finally:
        gcs.close()


def test_wind_comes_with_the_extra3_stream(swarm: Swarm) -> None:
    gcs = Gcs(swarm.vehicles[2].gcs_port)
    try:
        _param(gcs, 3, "EK3_DRAG_MCOEF", 0.2)
        _take_off(gcs, 3, 10.0)
        gcs.mav.request_data_stream_send(3, 1, M.MAV_DATA_STREAM_EXTRA3, 2, 1)
        msg = gcs.recv("WIND", src=3, timeout=30, cond=lambda w: abs(w.speed - 4.0) < 0.05)
        assert msg is not None
        assert msg.direction == pytest.approx(-135.0, abs=1.0)  # from the south-west (225°)
    finally:
        gcs.close()
