"""Mission protocol server and AUTO flight, over real UDP, including a lossy link."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from sitl_helpers import (
    FAST_START,
    HOME,
    Gcs,
    M,
    SitlProcess,
    download,
    fast_config,
    item,
    sitl_process,
    upload,
)

GUIDED, AUTO = 4, 3
LAT, LON = 47.3978, 8.5456


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    cfg = fast_config(tmp_path_factory.mktemp("cfg") / "swarm.json")
    args = ["--vehicles", "4", "--home", HOME, "--base-port", "0", "--speedup", "10"]
    with sitl_process(*args, "--config", str(cfg), "--control-port", "0", "--seed", "3",
                      vehicles=4) as p:  # fmt: skip
        yield p


def _plan(n: int) -> list[object]:
    items = [item(0, 16, LAT, LON, 0.0, frame=0)]
    items.append(item(1, 22, alt=10.0))
    for k in range(2, n):
        items.append(item(k, 16, LAT + 1e-5 * k, LON - 1e-5 * k, 10.0 + k, p1=float(k % 3)))
    return items


def _to(target: int, msg: object) -> object:
    msg.target_system = target  # type: ignore[attr-defined]
    return msg


READ_BACK_FRAME = {6: 3, 5: 0, 11: 10}  # ArduPilot returns the frames it stores


def _same(a: Any, b: Any) -> bool:
    """``b`` (downloaded) is ``a`` (uploaded) as ArduPilot reads it back (a fence point: in
    frame 0, without its altitude, as ArduCopter 4.5.5 returns it)."""
    fields = ("seq", "command", "param1", "param2", "x", "y", "mission_type")
    if a.mission_type == 1:
        return bool(b.frame == 0 and b.z == 0 and all(getattr(a, f) == getattr(b, f)
                                                       for f in fields))  # fmt: skip
    frame = READ_BACK_FRAME.get(a.frame, a.frame) if a.mission_type == 0 else a.frame
    return bool(
        frame == b.frame and a.z == b.z and all(getattr(a, f) == getattr(b, f) for f in fields)
    )


def test_upload_download_round_trip_with_home_at_seq0(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(1))
    try:
        assert gcs.wait_ready(1) is not None
        home = gcs.recv("HOME_POSITION", src=1, timeout=5)
        plan = _plan(30)
        assert upload(gcs, 1, plan) == M.MAV_MISSION_ACCEPTED
        got = download(gcs, 1)
        assert got is not None and len(got) == 30
        assert all(_same(a, b) for a, b in zip(plan[1:], got[1:], strict=True))
        # ArduPilot returns the vehicle's home as item 0
        assert (got[0].x, got[0].y) == (home.latitude, home.longitude)
        cur = gcs.recv("MISSION_CURRENT", src=1)
        assert cur.total == 29  # excludes home
        # fence and rally plans are separate
        fence = [
            item(
                k,
                5001,
                LAT + 1e-4 * (k % 2),
                LON + 1e-4 * (k // 2),
                p1=4.0,
                frame=5,
                mission_type=1,
            )
            for k in range(4)
        ]
        assert upload(gcs, 1, fence, mission_type=1) == M.MAV_MISSION_ACCEPTED
        rally = [item(0, 5100, LAT, LON, 20.0, mission_type=2)]
        assert upload(gcs, 1, rally, mission_type=2) == M.MAV_MISSION_ACCEPTED
        got_fence = download(gcs, 1, mission_type=1)
        assert got_fence is not None and all(
            _same(a, b) for a, b in zip(fence, got_fence, strict=True)
        )
        assert len(download(gcs, 1) or []) == 30  # the mission is untouched
        # clear
        gcs.mav.mission_clear_all_send(1, 1, 2)
        ack = gcs.recv("MISSION_ACK", src=1, cond=lambda a: a.mission_type == 2)
        assert ack.type == M.MAV_MISSION_ACCEPTED
        assert download(gcs, 1, mission_type=2) == []
    finally:
        gcs.close()


def test_round_trip_through_lossy_duplicating_link(sitl: SitlProcess) -> None:
    sitl.control(cmd="link", sysid=2, link="gcs", drop=25.0, duplicate=10.0)
    gcs = Gcs(sitl.port(2))
    try:
        plan = _plan(40)
        assert upload(gcs, 2, plan, timeout=0.3, retries=30) == M.MAV_MISSION_ACCEPTED
        got = download(gcs, 2, timeout=0.3, retries=30)
        assert got is not None and len(got) == 40
        assert all(_same(a, b) for a, b in zip(plan[1:], got[1:], strict=True))
        counters = sitl.control(cmd="state", sysid=2)["links"]["gcs"]["counters"]
        assert counters["dropped"] > 10 and counters["duplicated"] > 0  # the faults were real
    finally:
        sitl.control(cmd="clear", sysid=2)
        gcs.close()


def test_protocol_errors_are_acked(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(3))
    try:
        mav = gcs.mav
        mav.mission_count_send(3, 1, 3, 0)
        req = gcs.recv("MISSION_REQUEST", src=3)  # ArduPilot asks with MISSION_REQUEST
        assert req.seq == 0
        mav.send(_to(3, item(2, 16, LAT, LON, 5.0)))  # out of sequence
        ack = gcs.recv("MISSION_ACK", src=3)
        assert ack.type == M.MAV_MISSION_INVALID_SEQUENCE
        # a second GCS may not interleave an upload
        other = Gcs(sitl.port(3), sysid=254)
        other.mav.mission_count_send(3, 1, 2, 0)
        assert other.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_DENIED
        other.close()
        # the vehicle re-requests after its 1 s (simulated) timeout
        again = gcs.recv("MISSION_REQUEST", src=3, timeout=2.5)
        assert again is not None and again.seq == 0
        mav.send(_to(3, item(0, 16, LAT, LON, 0.0, frame=0)))
        assert gcs.recv("MISSION_REQUEST", src=3).seq == 1
        mav.send(_to(3, item(0, 16, LAT, LON, 0.0, frame=0)))  # a duplicate: refused, not fatal
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_INVALID_SEQUENCE
        bad = item(1, 16, 95.0, LON, 5.0)  # latitude out of range
        mav.send(_to(3, bad))
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_INVALID_PARAM5_X
        mav.mission_count_send(3, 1, 9999, 0)
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_NO_SPACE
        mav.mission_request_int_send(3, 1, 57, 0)
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_ERROR
        unsupported = item(0, 31000, LAT, LON, 5.0)  # MAV_CMD_USER_1
        mav.mission_count_send(3, 1, 1, 0)
        gcs.recv("MISSION_REQUEST", src=3)
        mav.send(_to(3, unsupported))
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_UNSUPPORTED
        # partial write replaces a slice in place
        plan = _plan(6)
        assert upload(gcs, 3, plan) == M.MAV_MISSION_ACCEPTED
        mav.mission_write_partial_list_send(3, 1, 2, 3, 0)
        for seq in (2, 3):
            req = gcs.recv("MISSION_REQUEST", src=3)
            assert req.seq == seq
            mav.send(_to(3, item(seq, 16, LAT, LON, 99.0)))
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_ACCEPTED
        got = download(gcs, 3)
        assert [round(g.z) for g in got[1:]] == [10, 99, 99, 14, 15]
        mav.mission_write_partial_list_send(3, 1, 4, 2, 0)
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_ERROR
    finally:
        gcs.close()


def test_auto_flies_mission_with_do_jump_and_lands(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(4))
    try:
        assert gcs.wait_ready(4) is not None
        plan = [
            item(0, 16, LAT, LON, 0.0, frame=0),
            item(1, 22, alt=8.0),
            item(2, 16, LAT + 1e-4, LON, 8.0),
            item(3, 16, LAT, LON + 1e-4, 8.0),
            item(4, 177, p1=2, p2=1),  # DO_JUMP to 2, repeat once
            item(5, 21, LAT, LON),  # NAV_LAND here
        ]
        assert upload(gcs, 4, plan) == M.MAV_MISSION_ACCEPTED
        # AUTO without being armed is allowed, but the mission waits
        assert gcs.set_mode(4, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(4, M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        assert gcs.wait_mode(4, AUTO) is not None
        reached = []
        for _ in range(20):
            msg = gcs.recv("MISSION_ITEM_REACHED", src=4, timeout=10)
            assert msg is not None, f"stalled after {reached}"
            reached.append(msg.seq)
            if msg.seq == 5:
                break
        assert reached == [1, 2, 3, 2, 3, 5]
        hb = gcs.recv(
            "HEARTBEAT",
            src=4,
            src_comp=1,
            timeout=5,
            cond=lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
        )
        assert hb is not None
        pos = gcs.position(4)
        assert abs(pos.lat - round(LAT * 1e7)) < 30 and abs(pos.lon - round(LON * 1e7)) < 30
        assert gcs.recv("MISSION_CURRENT", src=4).mission_state == M.MISSION_STATE_COMPLETE
    finally:
        gcs.close()


def test_auto_refused_without_mission_and_armed_without_takeoff(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(3))
    try:
        assert gcs.wait_ready(3) is not None
        gcs.mav.mission_clear_all_send(3, 1, 0)
        assert gcs.recv("MISSION_ACK", src=3).type == M.MAV_MISSION_ACCEPTED
        assert download(gcs, 3) == []  # a cleared mission holds nothing (item 0 still reads)
        assert gcs.set_mode(3, AUTO) == M.MAV_RESULT_ACCEPTED  # disarmed: any mode
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
        assert any(t.text == "Arm: Mode requires mission" for t in gcs.history("STATUSTEXT"))
        assert gcs.set_mode(3, GUIDED) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.set_mode(3, AUTO) == M.MAV_RESULT_FAILED  # armed: no mission
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
        plan = [item(0, 16, LAT, LON, 0.0, frame=0), item(1, 16, LAT, LON, 10.0)]
        assert upload(gcs, 3, plan) == M.MAV_MISSION_ACCEPTED
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert gcs.set_mode(3, AUTO) == M.MAV_RESULT_FAILED  # "Auto: Missing Takeoff Cmd"
        assert any("Missing Takeoff" in t.text for t in gcs.history("STATUSTEXT", src=3))
        assert gcs.recv("HEARTBEAT", src=3, src_comp=1).custom_mode == GUIDED
        assert gcs.command(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


def test_do_jump_forever_loops_until_the_mode_changes() -> None:
    from sitl import Swarm

    with Swarm(vehicles=1, home=HOME, base_port=0, speedup=40.0,
               config={"defaults": FAST_START}) as s:  # fmt: skip
        gcs = Gcs(s.vehicles[0].gcs_port)
        try:
            assert gcs.wait_ready(1) is not None
            plan = [
                item(0, 16, LAT, LON, 0.0, frame=0),
                item(1, 22, alt=5.0),
                item(2, 16, LAT + 5e-5, LON, 5.0),
                item(3, 16, LAT, LON, 5.0),
                item(4, 177, p1=2, p2=-1),  # DO_JUMP to 2 forever
                item(5, 21),  # never reached
            ]
            assert upload(gcs, 1, plan) == M.MAV_MISSION_ACCEPTED
            assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED
            assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert gcs.set_mode(1, AUTO) == M.MAV_RESULT_ACCEPTED  # starts with NAV_TAKEOFF
            laps = 0
            for _ in range(40):
                msg = gcs.recv("MISSION_ITEM_REACHED", src=1, timeout=5)
                assert msg is not None and msg.seq != 5
                laps += msg.seq == 3
                if laps == 4:
                    break
            assert laps == 4
            assert gcs.command(1, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
            hb = gcs.recv(
                "HEARTBEAT",
                src=1,
                src_comp=1,
                timeout=10,
                cond=lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
            )
            assert hb is not None and hb.custom_mode == 9
        finally:
            gcs.close()
