"""Every fault of the control channel behaves, and can be cleared (real subprocess)."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator

import pytest
from sitl_helpers import HOME, Gcs, M, SitlProcess, control_raw, fast_config, sitl_process

GUIDED = 4
#: vehicle 1 starts up slower, so a reboot can be watched going through it
SLOW = {"gps_fix_delay": 6.0, "ekf_origin_delay": 8.0, "ekf_delay": 10.0}


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    cfg = fast_config(tmp_path_factory.mktemp("cfg") / "swarm.json", [SLOW])
    args = ["--vehicles", "6", "--home", HOME, "--base-port", "0", "--speedup", "5"]
    with sitl_process(*args, "--config", str(cfg), "--control-port", "0", "--seed", "11",
                      vehicles=6) as p:  # fmt: skip
        yield p


def _count(gcs: Gcs, seconds: float, src: int) -> list[int]:
    """Sequence numbers of every message from ``src`` during ``seconds``."""
    seqs: list[int] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = gcs.m.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_srcSystem() == src and msg.get_type() != "BAD_DATA":
            seqs.append(msg.get_seq())
    return seqs


def _fly(gcs: Gcs, sysid: int, alt: float) -> None:
    assert gcs.wait_ready(sysid) is not None
    assert gcs.set_mode(sysid, GUIDED) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == 0
    p = gcs.recv(
        "GLOBAL_POSITION_INT",
        src=sysid,
        timeout=10,
        cond=lambda p: p.relative_alt > alt * 1000 - 300,
    )
    assert p is not None


def test_kill_silences_and_revive_reboots(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(1))
    try:
        _fly(gcs, 1, 6.0)
        sitl.control(cmd="kill", sysid=1)
        gcs.drain(0.1)
        assert _count(gcs, 1.0, 1) == []  # silent
        assert gcs.command(1, M.MAV_CMD_REQUEST_MESSAGE, 148, retries=1) is None
        state = sitl.control(cmd="state", sysid=1)
        assert not state["alive"] and not state["armed"]
        assert state["relative_alt"] < 0.1  # it fell
        sitl.control(cmd="revive", sysid=1)
        hb = gcs.recv("HEARTBEAT", src=1, src_comp=1, timeout=2)
        assert hb is not None and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == 0  # rebooted into STABILIZE
        # a reboot forgets the link's message intervals, as ArduCopter does: ask again
        assert gcs.recv("GLOBAL_POSITION_INT", src=1, timeout=0.3, ask=False) is None
        gcs.ask(1, "GLOBAL_POSITION_INT", hz=4)
        gcs.ask(1, "EKF_STATUS_REPORT", hz=2)
        pos = gcs.position(1)
        assert pos.time_boot_ms < 5000 and pos.lat == 0  # fresh boot, no fix yet
        # ... and the EKF starts up again: arming refused until it uses GPS
        ekf = gcs.recv("EKF_STATUS_REPORT", src=1)
        assert ekf.flags & M.EKF_CONST_POS_MODE and not ekf.flags & M.EKF_POS_HORIZ_ABS
        assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        ready = gcs.wait_ready(1)
        assert ready is not None
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


def test_cut_link_is_silent_on_that_link_only(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(2))
    agent = Gcs(sitl.port(2, "companion"), sysid=2, compid=191)
    try:
        assert gcs.recv("HEARTBEAT", src=2) is not None
        sitl.control(cmd="link", sysid=2, link="gcs", cut=True)
        gcs.drain(0.1)
        assert _count(gcs, 0.8, 2) == []
        assert agent.recv("HEARTBEAT", src=2, src_comp=1, timeout=1) is not None
        assert gcs.command(2, M.MAV_CMD_REQUEST_MESSAGE, 148, retries=1) is None
        sitl.control(cmd="clear", sysid=2, link="gcs")
        assert gcs.command(2, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()
        agent.close()


def test_drop_duplicate_reorder_corrupt(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(3))
    try:
        assert gcs.recv("HEARTBEAT", src=3) is not None
        gcs.ask(3, "GLOBAL_POSITION_INT", hz=20)
        gcs.drain(0.2)
        base = len(_count(gcs, 1.5, 3))
        assert base > 120  # 21 msg/s simulated at x5
        sitl.control(cmd="link", sysid=3, link="gcs", drop=50.0)
        dropped = len(_count(gcs, 1.5, 3))
        assert 0.3 * base < dropped < 0.7 * base
        sitl.control(cmd="link", sysid=3, link="gcs", drop=0.0, duplicate=100.0)
        seqs = _count(gcs, 1.0, 3)
        pairs = sum(1 for a, b in itertools.pairwise(seqs) if a == b)
        assert pairs >= 0.4 * len(seqs)
        sitl.control(cmd="link", sysid=3, link="gcs", duplicate=0.0, reorder=50.0)
        seqs = _count(gcs, 1.5, 3)
        backwards = sum(1 for a, b in itertools.pairwise(seqs) if 0 < (a - b) % 256 < 128)
        assert backwards >= 5
        sitl.control(cmd="link", sysid=3, link="gcs", reorder=0.0, corrupt=100.0)
        gcs.drain(0.3)
        errors_before = gcs.mav.total_receive_errors
        assert _count(gcs, 1.0, 3) == []
        assert gcs.mav.total_receive_errors > errors_before  # frames arrive, CRC fails
        sitl.control(cmd="clear", sysid=3)
        gcs.drain(0.3)
        assert len(_count(gcs, 1.0, 3)) > 40
        faults = sitl.control(cmd="state", sysid=3)["links"]["gcs"]["faults"]
        assert faults == {
            "cut": False,
            "drop": 0.0,
            "duplicate": 0.0,
            "reorder": 0.0,
            "corrupt": 0.0,
        }
    finally:
        gcs.close()


def test_battery_drain_fail_and_recharge(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(4))
    try:
        assert gcs.wait_gps(4) is not None
        sitl.control(cmd="battery", sysid=4, to_percent=15.0)
        bs = gcs.recv("BATTERY_STATUS", src=4, cond=lambda b: b.battery_remaining <= 15)
        assert bs is not None and bs.charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
        assert bs.energy_consumed > 0 and bs.current_consumed > 0
        assert bs.voltages[0] < 16_000
        sitl.control(cmd="recharge", sysid=4)
        bs = gcs.recv("BATTERY_STATUS", src=4, cond=lambda b: b.battery_remaining >= 99)
        assert bs is not None
        _fly(gcs, 4, 15.0)
        with pytest.raises(AssertionError, match="disarmed"):
            sitl.control(cmd="recharge", sysid=4)
        # a faster drain shows in the true energy
        e0 = sitl.control(cmd="state", sysid=4)["battery"]["energy_wh"]
        time.sleep(0.4)
        e1 = sitl.control(cmd="state", sysid=4)["battery"]["energy_wh"]
        sitl.control(cmd="battery", sysid=4, drain_factor=20.0)
        time.sleep(0.4)
        e2 = sitl.control(cmd="state", sysid=4)["battery"]["energy_wh"]
        assert (e1 - e2) > 8 * (e0 - e1)
        # a failed battery: power is lost, the vehicle falls and disarms; the autopilot reports it
        sitl.control(cmd="battery", sysid=4, drain_factor=1.0, fail=True)
        bs = gcs.recv("BATTERY_STATUS", src=4, cond=lambda b: b.charge_state == 5)
        assert bs is not None and bs.battery_remaining == 0  # MAV_BATTERY_CHARGE_STATE_FAILED
        hb = gcs.recv(
            "HEARTBEAT", src=4, src_comp=1, timeout=3, cond=lambda h: not h.base_mode & 128
        )
        assert hb is not None and hb.system_status == M.MAV_STATE_CRITICAL
        assert gcs.position(4).relative_alt < 200
        assert gcs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        sitl.control(cmd="clear", sysid=4)
        assert gcs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


def test_per_cent_left_is_the_charge_drawn_against_batt_capacity(sitl: SitlProcess) -> None:
    """As ArduCopter's monitor (measured on 4.5.5 SITL): battery_remaining is
    floor(100 (1 - mAh drawn / BATT_CAPACITY)), of the parameter as set, not the energy left
    (above nominal volts a Wh costs fewer mAh: the two part in a long flight)."""
    gcs = Gcs(sitl.port(5))
    try:
        _fly(gcs, 5, 10.0)
        gcs.mav.param_request_read_send(5, 1, b"BATT_CAPACITY", -1)
        pv = gcs.recv("PARAM_VALUE", src=5, ask=False, cond=lambda m: m.param_id == "BATT_CAPACITY")
        capacity = float(pv.param_value)
        sitl.control(cmd="battery", sysid=5, drain_factor=5.0)
        seen = []
        while not seen or seen[-1].battery_remaining >= 60:
            bs = gcs.recv("BATTERY_STATUS", src=5, timeout=30)
            assert bs is not None, seen[-1:]
            seen.append(bs)
        sitl.control(cmd="battery", sysid=5, drain_factor=1.0)
        for bs in seen:
            mah = bs.current_consumed
            lo = math.floor(100.0 * (1.0 - (mah + 1) / capacity))
            hi = math.floor(100.0 * (1.0 - max(mah - 1, 0) / capacity))
            assert lo <= bs.battery_remaining <= hi, (bs.battery_remaining, mah, capacity)
        # the per cent follows the parameter, as ArduPilot's does: half the capacity set
        gcs.mav.param_set_send(5, 1, b"BATT_CAPACITY", capacity / 2, M.MAV_PARAM_TYPE_REAL32)
        half = gcs.recv(
            "BATTERY_STATUS", src=5, timeout=10,
            cond=lambda b: b.battery_remaining
            <= max(100 * (1 - 2 * b.current_consumed / capacity), 0) + 1,
        )  # fmt: skip
        assert half is not None
        gcs.mav.param_set_send(5, 1, b"BATT_CAPACITY", capacity, M.MAV_PARAM_TYPE_REAL32)
    finally:
        gcs.close()


def test_control_channel_reports_errors(sitl: SitlProcess) -> None:
    port = sitl.control_port
    assert control_raw(port, b"not json")["ok"] is False
    reply = control_raw(port, b'{"id": 7, "cmd": "kill", "sysid": 99}')
    assert reply == {"id": 7, "ok": False, "error": "no vehicle with sysid 99"}
    assert control_raw(port, b'{"cmd": "fly"}')["ok"] is False
    bad = control_raw(port, b'{"cmd": "link", "sysid": 5, "link": "gcs", "drop": 150}')
    assert bad["ok"] is False and "0..100" in bad["error"]
    ping = sitl.control(cmd="ping")
    assert ping["vehicles"] == 6 and ping["speedup"] == 5.0 and ping["sim_time"] > 0


def test_place_carries_a_vehicle_on_the_ground_only(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(6))
    try:
        assert gcs.wait_gps(6) is not None
        before = sitl.control(cmd="state", sysid=6)
        lat, lon = before["lat"] + 0.001, before["lon"] - 0.001  # ~110 m north, ~85 m west
        sitl.control(cmd="place", sysid=6, lat=lat, lon=lon)
        after = sitl.control(cmd="state", sysid=6)
        assert abs(after["lat"] - lat) < 1e-9 and abs(after["lon"] - lon) < 1e-9
        assert not after["airborne"] and after["relative_alt"] == pytest.approx(0.0, abs=0.01)
        pos = gcs.recv(
            "GLOBAL_POSITION_INT", src=6, cond=lambda p: abs(p.lat - lat * 1e7) < 50, timeout=3
        )
        assert pos is not None  # its telemetry reports the new spot
        with pytest.raises(AssertionError, match="numeric lat"):
            sitl.control(cmd="place", sysid=6, lat="north", lon=lon)
        _fly(gcs, 6, 8.0)
        with pytest.raises(AssertionError, match="disarmed on the ground"):
            sitl.control(cmd="place", sysid=6, lat=lat, lon=lon)
    finally:
        gcs.close()


def test_pause_stops_simulated_time_and_the_links_still_answer(sitl: SitlProcess) -> None:
    """What tests use to act "before the drone gets there" on simulated time, not wall luck."""
    assert control_raw(sitl.control_port, b'{"cmd": "pause", "paused": "yes"}')["ok"] is False
    stood = sitl.control(cmd="pause", paused=True)["sim_time"]
    gcs = Gcs(sitl.port(2))
    try:
        assert gcs.command(2, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        assert sitl.control(cmd="ping")["sim_time"] == stood  # it answered; time stood still
    finally:
        gcs.close()
        went_on = sitl.control(cmd="pause", paused=False)
    assert not went_on["paused"]
    wait_for_sim = time.monotonic() + 10
    while sitl.control(cmd="ping")["sim_time"] <= stood and time.monotonic() < wait_for_sim:
        time.sleep(0.02)
    assert sitl.control(cmd="ping")["sim_time"] > stood
