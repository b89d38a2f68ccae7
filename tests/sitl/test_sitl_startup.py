"""The EKF start-up with the default (ArduCopter 4.5.5) timing: GPS fix, origin and home, GPS
use; what arming and mode changes do meanwhile; the same again after a reboot. The parity
test (tests/ardupilot/test_parity.py) checks the same against the real autopilot."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from sitl_helpers import HOME, Gcs, M

from sitl import Swarm

SPEEDUP = 25.0
GUIDED, STABILIZE = 4, 0
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK


@pytest.fixture()
def gcs() -> Iterator[Gcs]:
    with Swarm(vehicles=1, home=HOME, base_port=0, speedup=SPEEDUP) as swarm:
        g = Gcs(swarm.vehicles[0].gcs_port)
        try:
            yield g
        finally:
            g.close()


def _ask_startup_streams(gcs: Gcs) -> None:
    for kind in ("SYSTEM_TIME", "EKF_STATUS_REPORT", "SYS_STATUS", "GPS_RAW_INT"):
        gcs.ask(1, kind, hz=1.0)


def _said(gcs: Gcs, text: str) -> bool:
    """``text`` came already, or comes within a second."""
    if any(t.text == text for t in gcs.history("STATUSTEXT", src=1)):
        return True
    return gcs.recv("STATUSTEXT", src=1, ask=False, timeout=1, cond=lambda t: t.text == text)


def _boot_s(gcs: Gcs) -> float:
    msg = gcs.recv("SYSTEM_TIME", src=1, ask=False)
    assert msg is not None
    return float(msg.time_boot_ms) / 1000.0


def _fixed_at(gcs: Gcs, fix: Any, t: float) -> None:
    """The fix came at ``t`` s after boot: the GPS_RAW_INT before ``fix`` had none and was sent
    before ``t``, ``fix`` at or after it, one stream interval (1 s) apart. The stream's phase is
    set by when the ask arrived, which a loaded machine moves, so ``fix`` itself may come up to
    a second after ``t``."""
    before = [g for g in gcs.history("GPS_RAW_INT", src=1) if g.fix_type < 3]
    assert before, "no GPS_RAW_INT without a fix came before the fix"
    last = before[-1].time_usec / 1e6
    first = fix.time_usec / 1e6
    assert last - 0.05 <= t <= first + 0.05, (last, first)  # 0.05: one physics step
    assert first - last == pytest.approx(1.0, abs=0.1)


def _until_boot(gcs: Gcs, t: float) -> Any:
    return gcs.recv(
        "SYSTEM_TIME", src=1, ask=False, timeout=10, cond=lambda m: m.time_boot_ms >= t * 1000
    )


def test_default_start_up_is_arducopters(gcs: Gcs) -> None:
    _ask_startup_streams(gcs)
    assert _boot_s(gcs) < 10.0
    assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED  # disarmed: accepted at once
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    assert _said(gcs, "Arm: AHRS: waiting for home")
    fix = gcs.recv("GPS_RAW_INT", src=1, ask=False, timeout=5, cond=lambda g: g.fix_type >= 3)
    assert fix is not None
    _fixed_at(gcs, fix, 10.0)
    home = gcs.recv("HOME_POSITION", src=1, ask=False, timeout=5)  # unasked, when it is set
    assert home is not None and home.time_usec / 1e6 == pytest.approx(20.0, abs=0.2)
    assert gcs.history("GPS_GLOBAL_ORIGIN", src=1)
    assert _said(gcs, "EKF3 IMU0 origin set")
    # home known, no GPS in the EKF yet: position modes refuse to arm, STABILIZE does not
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    assert _said(gcs, "Arm: Need Position Estimate")
    assert gcs.set_mode(1, STABILIZE) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_FAILED  # armed: GUIDED needs a position
    assert _said(gcs, "Mode change to GUIDED failed: requires position")
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED
    assert _until_boot(gcs, 31.0) is not None
    assert _said(gcs, "PreArm: Need Position Estimate")  # every 30 s while disarmed
    ready = gcs.wait_ready(1, timeout=10)
    assert ready is not None and ready.flags == 831
    assert _said(gcs, "EKF3 IMU0 is using GPS")
    ekf = [(e.flags, e) for e in gcs.history("EKF_STATUS_REPORT", src=1)]
    assert {f for f, _ in ekf[:-1]} == {167}  # constant position mode until then
    status = [s.onboard_control_sensors_health for s in gcs.history("SYS_STATUS", src=1)]
    assert not any(h & PREARM for h in status[:-2])
    assert gcs.recv("SYS_STATUS", src=1, ask=False).onboard_control_sensors_health & PREARM
    assert 40.0 <= _boot_s(gcs) <= 43.5  # ArduCopter: 41 s
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED


def test_a_reboot_starts_the_ekf_again(gcs: Gcs) -> None:
    _ask_startup_streams(gcs)
    assert gcs.wait_ready(1, timeout=10) is not None
    assert gcs.command(1, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == M.MAV_RESULT_ACCEPTED
    # a rebooted autopilot streams nothing again until asked, and starts up from scratch
    hb = gcs.recv("HEARTBEAT", src=1, src_comp=1, ask=False, cond=lambda h: h.custom_mode == 0)
    assert hb is not None
    _ask_startup_streams(gcs)
    assert _boot_s(gcs) < 10.0
    ekf = gcs.recv("EKF_STATUS_REPORT", src=1, ask=False)
    assert ekf is not None and ekf.flags == 167
    assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    ready = gcs.wait_ready(1, timeout=10)
    assert ready is not None
    assert 40.0 <= _boot_s(gcs) <= 43.5
