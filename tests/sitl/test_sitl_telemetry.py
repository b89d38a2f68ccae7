"""Telemetry rates, message requests, parameters and heterogeneous vehicles (Python API)."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Iterator

import pytest
from sitl_helpers import FAST_START, HOME, Gcs, M

from sitl import ConfigError, ControlError, Swarm, VehicleConfig

SPEEDUP = 5.0
#: what a vehicle sends unasked: its heartbeat and time-sync request, texts, and the EKF
#: origin and home once, when they are set
UNASKED = {"HEARTBEAT", "TIMESYNC", "STATUSTEXT", "GPS_GLOBAL_ORIGIN", "HOME_POSITION"}


@pytest.fixture(scope="module")
def swarm() -> Iterator[Swarm]:
    configs = [
        VehicleConfig(sysid=1, home=(47.3977, 8.5456, 488.0), **FAST_START),
        VehicleConfig(sysid=2, home=(47.3980, 8.5460, 490.0), speed_h=6.0, **FAST_START),
        VehicleConfig(sysid=7, home=(-35.3632, 149.1652, 584.0), battery_wh=40.0, **FAST_START),
    ]
    with Swarm(vehicle_configs=configs, base_port=0, speedup=SPEEDUP) as s:
        yield s


def _count(gcs: Gcs, seconds: float, src: int) -> dict[str, int]:
    counts: dict[str, int] = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = gcs.m.recv_match(blocking=True, timeout=0.05)
        if msg is not None and msg.get_srcSystem() == src:
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    return counts


def test_only_heartbeats_until_asked_then_rates_in_simulated_time_per_link(swarm: Swarm) -> None:
    """As ArduCopter with SRn_* 0: HEARTBEAT (1 Hz) and TIMESYNC (every 10 s) until a client
    asks; what one link asks for streams on that link only."""
    gcs = Gcs(swarm.vehicles[0].gcs_port)
    other = Gcs(swarm.vehicles[0].companion_port, sysid=250)
    try:
        assert gcs.recv("HEARTBEAT", src=1, ask=False) is not None
        counts = _count(gcs, 12.0 / SPEEDUP, 1)
        assert set(counts) <= UNASKED, counts
        assert counts["HEARTBEAT"] == pytest.approx(12, abs=2)
        # REQUEST_DATA_STREAM: a group at its rate (simulated time) on this link
        gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTENDED_STATUS, 2, 1)
        gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_POSITION, 4, 1)
        first = gcs.recv("GLOBAL_POSITION_INT", src=1, ask=False)
        t0 = time.monotonic()
        other.drain(0.05)
        counts = _count(gcs, 2.0, 1)
        last = gcs.recv("GLOBAL_POSITION_INT", src=1, ask=False)
        sim = 2.0 * SPEEDUP
        for kind, hz in [
            ("HEARTBEAT", 1), ("GLOBAL_POSITION_INT", 4), ("LOCAL_POSITION_NED", 4),
            ("SYS_STATUS", 2), ("GPS_RAW_INT", 2), ("MISSION_CURRENT", 2),
        ]:  # fmt: skip
            assert counts.get(kind, 0) == pytest.approx(hz * sim, rel=0.3), kind
        assert "BATTERY_STATUS" not in counts and "EXTENDED_SYS_STATE" not in counts
        boot_rate = (last.time_boot_ms - first.time_boot_ms) / 1000 / (time.monotonic() - t0)
        assert boot_rate == pytest.approx(SPEEDUP, rel=0.3)
        assert set(_count(other, 1.0, 1)) <= UNASKED
        gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0)
        gcs.drain(0.3)
        assert set(_count(gcs, 1.0, 1)) <= UNASKED
    finally:
        gcs.close()
        other.close()


def test_set_message_interval_and_request_message(swarm: Swarm) -> None:
    gcs = Gcs(swarm.vehicles[0].gcs_port)
    try:
        gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 50_000) == 0  # 20 Hz
        gcs.drain(0.2)
        assert _count(gcs, 1.0, 1)["GLOBAL_POSITION_INT"] == pytest.approx(20 * SPEEDUP, rel=0.25)
        assert gcs.command(1, M.MAV_CMD_GET_MESSAGE_INTERVAL, gpi) == 0
        assert gcs.history("MESSAGE_INTERVAL", src=1)[-1].interval_us == 50_000
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, -1) == 0
        gcs.drain(0.2)
        assert "GLOBAL_POSITION_INT" not in _count(gcs, 0.6, 1)
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 50_000) == 0
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi, 0) == 0  # default: off
        gcs.drain(0.2)
        assert "GLOBAL_POSITION_INT" not in _count(gcs, 0.6, 1)
        assert gcs.command(1, M.MAV_CMD_GET_MESSAGE_INTERVAL, gpi) == 0
        assert gcs.history("MESSAGE_INTERVAL", src=1)[-1].interval_us == -1
        att = M.MAVLINK_MSG_ID_ATTITUDE
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 250_000) == 0
        assert gcs.recv("ATTITUDE", src=1) is not None
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == 0
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_DENIED
        assert gcs.command(1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 9999) == M.MAV_RESULT_FAILED
        assert gcs.command(1, M.MAV_CMD_REQUEST_MESSAGE, 148) == 0
        av = gcs.history("AUTOPILOT_VERSION", src=1)[-1]
        caps = av.capabilities
        for bit in (
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
            M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
            M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
            M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        ):
            assert caps & bit
        assert av.flight_sw_version >> 8 == (4 << 16) | (5 << 8) | 5  # ArduCopter 4.5.5
        assert gcs.wait_ready(1) is not None
        assert gcs.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == 0
        home = gcs.history("HOME_POSITION", src=1)[-1]
        assert (home.latitude, home.longitude) == (473977000, 85456000)
        assert gcs.command(1, M.MAV_CMD_REQUEST_MESSAGE, 9999) == M.MAV_RESULT_FAILED
    finally:
        gcs.close()


def test_parameters_list_read_set(swarm: Swarm) -> None:
    gcs = Gcs(swarm.vehicles[1].gcs_port)
    try:
        gcs.mav.param_request_list_send(2, 1)
        params: dict[str, float] = {}
        count = None
        for _ in range(200):
            pv = gcs.recv("PARAM_VALUE", src=2, timeout=2)
            assert pv is not None
            params[pv.param_id] = pv.param_value
            count = pv.param_count
            if len(params) == count:
                break
        assert count is not None and len(params) == count
        assert params["SYSID_THISMAV"] == 2 and params["WPNAV_SPEED"] == 600.0
        assert params["SIM_SPEEDUP"] == SPEEDUP
        assert params["BATT_CAPACITY"] == pytest.approx(80 / 14.8 * 1000, abs=1)
        gcs.mav.param_request_read_send(2, 1, b"", 3)
        assert gcs.recv("PARAM_VALUE", src=2).param_index == 3
        gcs.mav.param_set_send(2, 1, b"WPNAV_SPEED", 300.0, M.MAV_PARAM_TYPE_REAL32)
        echo = gcs.recv("PARAM_VALUE", src=2, cond=lambda p: p.param_id == "WPNAV_SPEED")
        assert echo.param_value == 300.0
        gcs.mav.param_set_send(2, 1, b"SYSID_THISMAV", 9.0, M.MAV_PARAM_TYPE_INT16)
        assert (
            gcs.recv("PARAM_VALUE", src=2, cond=lambda p: p.param_id == "SYSID_THISMAV").param_value
            == 2
        )
        # the new WPNAV_SPEED limits the flight
        assert gcs.wait_ready(2) is not None
        assert gcs.set_mode(2, 4) == 0
        assert gcs.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert gcs.command(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
        assert gcs.recv(
            "GLOBAL_POSITION_INT", src=2, timeout=10, cond=lambda p: p.relative_alt > 4800
        )
        p = gcs.position(2)
        gcs.mav.set_position_target_global_int_send(
            0, 2, 1, 6, 0xDF8, p.lat + 3000, p.lon, 5.0, 0, 0, 0, 0, 0, 0, 0, 0
        )
        speeds = []
        for _ in range(60):
            q = gcs.position(2)
            speeds.append(math.hypot(q.vx, q.vy) / 100)
        assert 2.7 < max(speeds) <= 3.05
        assert gcs.command(2, M.MAV_CMD_NAV_LAND) == 0
    finally:
        gcs.close()


def test_heterogeneous_homes_and_batteries(swarm: Swarm) -> None:
    info = {v.sysid: v for v in swarm.vehicles}
    assert set(info) == {1, 2, 7}
    assert info[7].home == (-35.3632, 149.1652, 584.0)
    state = swarm.state(7)
    assert state["battery"]["capacity_wh"] == 40.0
    assert state["lat"] == pytest.approx(-35.3632) and state["alt"] == pytest.approx(584.0)
    gcs = Gcs(info[7].gcs_port)
    try:
        pos = gcs.recv("GLOBAL_POSITION_INT", src=7, timeout=5, cond=lambda p: p.lat != 0)
        assert pos.lat == -353632000 and pos.alt == 584000
    finally:
        gcs.close()


def test_async_context_manager_and_api_faults() -> None:
    async def main() -> None:
        async with Swarm(vehicles=2, home=HOME, base_port=0, speedup=20.0) as s:
            gcs = Gcs(s.vehicles[1].gcs_port)
            try:
                assert gcs.recv("HEARTBEAT", src=2, timeout=3) is not None
                s.kill(2)
                assert s.state(2)["alive"] is False
                s.clear_faults()
                assert s.state(2)["alive"] is True
                s.drain_battery(2, to_percent=50)
                assert s.state(2)["battery"]["remaining_pct"] == pytest.approx(50, abs=0.5)
                s.recharge(2)
                assert s.state(2)["battery"]["remaining_pct"] == pytest.approx(100, abs=0.5)
                assert s.set_link_fault(2, "companion", drop=10.0)["drop"] == 10.0
                assert s.ping()["vehicles"] == 2
            finally:
                gcs.close()

    asyncio.run(main())


def test_more_than_254_vehicles_repeat_sysids_and_are_picked_by_index() -> None:
    with Swarm(vehicles=300, home=HOME, base_port=0, speedup=1.0) as s:
        info = s.vehicles
        assert [v.sysid for v in info[:2]] == [1, 2] and info[254].sysid == 1
        assert len({v.gcs_port for v in info}) == 300
        with pytest.raises(ControlError, match="index"):
            s.state(1)
        assert s.state(index=254)["index"] == 254
        s.kill(index=254)
        assert s.state(index=254)["alive"] is False and s.state(index=0)["alive"] is True
    with pytest.raises(ConfigError, match="distinct sysid"):
        Swarm(vehicles=300, home=HOME, base_port=0, shared_gcs_port=0).start()
