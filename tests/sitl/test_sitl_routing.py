"""Routing between a vehicle's GCS and companion links, the shared GCS port, and signing."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from sitl_helpers import HOME, Gcs, M, SitlProcess, sitl_process

KEY = bytes(range(32))
COMPANION = 191  # MAV_COMP_ID_ONBOARD_COMPUTER


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    cfg: Path = tmp_path_factory.mktemp("cfg") / "swarm.toml"
    cfg.write_text(f'[[vehicle]]\n[[vehicle]]\n[[vehicle]]\nsigning_key = "{KEY.hex()}"\n')
    args = ["--vehicles", "3", "--home", HOME, "--base-port", "0", "--speedup", "5"]
    with sitl_process(*args, "--config", str(cfg), "--shared-gcs-port", "0", vehicles=3) as p:
        yield p


def test_gcs_reaches_companion_component_through_the_vehicle(sitl: SitlProcess) -> None:
    gcs = Gcs(sitl.port(1))
    agent = Gcs(sitl.port(1, "companion"), sysid=1, compid=COMPANION)
    try:
        # the agent announces itself; the vehicle learns where compid 191 lives
        agent.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        hb = gcs.recv(
            "HEARTBEAT",
            src=1,
            src_comp=COMPANION,
            timeout=3,
            cond=lambda h: h.type == M.MAV_TYPE_ONBOARD_CONTROLLER,
        )
        assert hb is not None
        # the agent also sees the autopilot's telemetry on its own link
        assert agent.recv("GLOBAL_POSITION_INT", src=1, src_comp=1) is not None
        # a command for the companion is forwarded, not executed by the autopilot
        gcs.mav.command_long_send(
            1, COMPANION, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        got = agent.recv("COMMAND_LONG", timeout=3)
        assert got is not None and got.target_component == COMPANION
        assert got.get_srcSystem() == 255 and got.get_srcComponent() == 190  # raw, unchanged
        assert not any(a.command == 400 for a in gcs.history("COMMAND_ACK", src=1))
        # the companion's answer and its parameters reach the GCS
        agent.mav.command_ack_send(400, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)
        ack = gcs.recv("COMMAND_ACK", src=1, src_comp=COMPANION, timeout=3)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        gcs.mav.param_request_read_send(1, COMPANION, b"SWARM_ID", -1)
        req = agent.recv("PARAM_REQUEST_READ", timeout=3)
        assert req is not None and req.param_id == "SWARM_ID"
        agent.mav.param_value_send(b"SWARM_ID", 3.0, M.MAV_PARAM_TYPE_INT32, 1, 0)
        pv = gcs.recv("PARAM_VALUE", src=1, src_comp=COMPANION, timeout=3)
        assert pv is not None and pv.param_value == 3.0
        # the autopilot still answers its own commands on the GCS link only
        assert gcs.command(1, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        assert agent.recv("COMMAND_ACK", timeout=0.5, cond=lambda a: a.command == 512) is None
    finally:
        gcs.close()
        agent.close()


def test_shared_port_serves_every_vehicle_by_sysid(sitl: SitlProcess) -> None:
    port = int(sitl.records[0]["shared_gcs_port"])
    gcs = Gcs(port)
    try:
        seen = set()
        for _ in range(60):
            hb = gcs.recv("HEARTBEAT", timeout=2, src_comp=1)
            assert hb is not None
            seen.add(hb.get_srcSystem())
            if seen == {1, 2, 3}:
                break
        assert seen == {1, 2, 3}
        # a command to sysid 2 is answered by vehicle 2 only
        assert gcs.command(2, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        acks = [a for a in gcs.history("COMMAND_ACK") if a.command == 512]
        assert {a.get_srcSystem() for a in acks} == {2}
        versions = gcs.history("AUTOPILOT_VERSION") or [gcs.recv("AUTOPILOT_VERSION", timeout=2)]
        assert [v.get_srcSystem() for v in versions] == [2]
        assert versions[0].uid == 2
        assert versions[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    finally:
        gcs.close()


def test_signed_vehicle_ignores_unsigned_and_forged_commands(sitl: SitlProcess) -> None:
    plain = Gcs(sitl.port(3))
    forged = Gcs(sitl.port(3), key=bytes(32))
    signed = Gcs(sitl.port(3), key=KEY)
    try:
        # what the vehicle sends is signed with its key
        hb = signed.recv("HEARTBEAT", src=3, src_comp=1, timeout=3)
        assert hb is not None and hb._signed
        assert plain.command(3, M.MAV_CMD_REQUEST_MESSAGE, 148, retries=2) is None
        assert forged.command(3, M.MAV_CMD_REQUEST_MESSAGE, 148, retries=2) is None
        plain.mav.param_set_send(3, 1, b"WPNAV_SPEED", 321.0, M.MAV_PARAM_TYPE_REAL32)
        assert signed.command(3, M.MAV_CMD_REQUEST_MESSAGE, 148) == M.MAV_RESULT_ACCEPTED
        signed.mav.param_request_read_send(3, 1, b"WPNAV_SPEED", -1)
        pv = signed.recv("PARAM_VALUE", src=3, timeout=3)
        assert pv is not None and pv.param_value == 1000.0  # the unsigned PARAM_SET was ignored
    finally:
        for g in (plain, forged, signed):
            g.close()


def test_records_describe_every_vehicle(sitl: SitlProcess) -> None:
    recs = sitl.records
    assert [r["sysid"] for r in recs] == [1, 2, 3]
    assert [r["signing"] for r in recs] == [False, False, True]
    assert len({r["gcs_port"] for r in recs} | {r["companion_port"] for r in recs}) == 6
    homes = {(r["home"]["lat"], r["home"]["lon"]) for r in recs}
    assert len(homes) == 3  # default pads are distinct
    json.dumps(recs)


def test_commands_for_a_component_never_heard_are_the_autopilots(sitl: SitlProcess) -> None:
    """ArduPilot's rule: a message for this system and a component no link has heard from is
    processed by the autopilot; once that component has spoken, it goes to its link only."""
    gcs = Gcs(sitl.port(2))
    try:
        assert gcs.command(2, M.MAV_CMD_DO_SET_MODE, 1, 5, comp=COMPANION) == 0  # LOITER
        ack = gcs.history("COMMAND_ACK", src=2)[-1]
        assert ack.get_srcComponent() == 1
        assert gcs.wait_mode(2, 5) is not None
        gcs.mav.mission_request_list_send(2, COMPANION, 0)
        assert gcs.recv("MISSION_COUNT", src=2) is not None  # the autopilot's mission server
        agent = Gcs(sitl.port(2, "companion"), sysid=2, compid=COMPANION)  # it speaks
        try:
            assert gcs.recv("HEARTBEAT", src=2, src_comp=COMPANION, timeout=3) is not None
            gcs.mav.command_long_send(2, COMPANION, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
            assert agent.recv("COMMAND_LONG", timeout=3) is not None  # forwarded ...
            assert gcs.recv("COMMAND_ACK", src=2, timeout=0.5) is None  # ... not executed
            assert gcs.recv("HEARTBEAT", src=2, src_comp=1).custom_mode == 5
        finally:
            agent.close()
    finally:
        gcs.close()
