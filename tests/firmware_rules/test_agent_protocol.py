"""The agent's wire contract on the ground, over real UDP through a ``python -m sitl`` vehicle:
state report, parameters, the table by the mission protocol (and its error codes), command
ACKs, and the CLI's handling of bad input. The agent runs in-process (Python API)."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from agent_helpers import (
    REPO,
    Sitl,
    bridge,
    plan_and_table,
    sitl_process,
    table_items,
    vehicle_entries,
)
from agent_ocu import AGENT, TinyOcu
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules import PARAMETERS, Agent, AgentState, table_crc
from firmware_rules._mission_server import MissionServer
from firmware_rules._table import Item

PLAN, TABLE = plan_and_table()


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Sitl, Agent, TinyOcu]]:
    tmp = tmp_path_factory.mktemp("protocol")
    with sitl_process(vehicle_entries(TABLE, [0]), tmp, speedup=5.0) as sitl:
        agent = Agent(autopilot=f"udpout:127.0.0.1:{sitl.port(0, 'companion')}", swarm_id=0)
        ocu = TinyOcu(sitl.port(0), sitl.sysid(0))
        with agent:
            assert ocu.agent_state(timeout=5.0) == AgentState.IDLE
            yield sitl, agent, ocu
        ocu.close()


def _items(ocu: TinyOcu) -> list[object]:
    return table_items(TABLE, ocu.target)


# ----------------------------------------------------------------------------- report
def test_reports_its_state_as_an_onboard_controller_of_the_vehicle(
    rig: tuple[Sitl, Agent, TinyOcu],
) -> None:
    _, agent, ocu = rig
    got = ocu.expect("HEARTBEAT", since=ocu.mark(), timeout=3.0)
    assert got is not None
    hb = got[1]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == AGENT
    assert hb.type == M.MAV_TYPE_ONBOARD_CONTROLLER and hb.autopilot == M.MAV_AUTOPILOT_INVALID
    assert hb.custom_mode == AgentState.IDLE and hb.system_status == M.MAV_STATE_STANDBY
    assert ocu.named("SWARM_ID") == 0
    left = ocu.named("E_LEFT")
    assert left is not None and 0.9 < left <= 1.0  # battery telemetry reached the agent
    assert ocu.named("LEG_TO") == -1
    assert agent.status().sysid == 1 and agent.status().state is AgentState.IDLE


# ------------------------------------------------------------------------------ params
def test_parameter_list_read_and_set(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    _, agent, ocu = rig
    since = ocu.mark()
    ocu.send(M.MAVLink_param_request_list_message(ocu.target, AGENT))
    seen: dict[str, float] = {}
    for _ in PARAMETERS:
        got = ocu.expect("PARAM_VALUE", since=since, timeout=2.0)
        assert got is not None
        since, pv = got
        assert pv.param_type == M.MAV_PARAM_TYPE_REAL32 and pv.param_count == len(PARAMETERS)
        seen[pv.param_id] = pv.param_value
    assert set(seen) == {p.name for p in PARAMETERS}
    assert seen["SWARM_ID"] == 0 and seen["SWARM_K"] == 0
    # by index
    since = ocu.mark()
    ocu.send(M.MAVLink_param_request_read_message(ocu.target, AGENT, b"", 2))
    got = ocu.expect("PARAM_VALUE", since=since, timeout=1.0)
    assert got is not None and got[1].param_id == PARAMETERS[2].name
    # set, echo; refused values echo the unchanged value and say why
    assert ocu.set_param("SWARM_RESERVE", 0.25) == pytest.approx(0.25)
    since = ocu.mark()
    assert ocu.set_param("SWARM_RESERVE", 3.0) == pytest.approx(0.25)
    text = ocu.expect("STATUSTEXT", since=since, timeout=1.0)
    assert text is not None and "SWARM_RESERVE" in text[1].text
    assert ocu.set_param("SWARM_K", 2.5) == 0.0  # not a whole number
    assert ocu.set_param("SWARM_RESERVE", 0.2) == pytest.approx(0.2)
    assert agent.params["SWARM_RESERVE"] == pytest.approx(0.2)
    # unknown names are not answered
    since = ocu.mark()
    ocu.send(M.MAVLink_param_request_read_message(ocu.target, AGENT, b"NO_SUCH", -1))
    assert ocu.expect("PARAM_VALUE", since=since, timeout=0.5) is None


# ----------------------------------------------------------------------------- mission
def test_table_upload_read_back_and_checksum(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    _, agent, ocu = rig
    items = _items(ocu)
    assert ocu.upload(items) == M.MAV_MISSION_ACCEPTED
    back = ocu.download()
    assert back is not None and len(back) == len(items)
    for sent, got in zip(items, back, strict=True):
        assert (got.seq, got.frame, got.command, got.x, got.y) == (
            sent.seq, sent.frame, sent.command, sent.x, sent.y,  # type: ignore[attr-defined]
        )  # fmt: skip
        assert got.z == pytest.approx(sent.z)  # type: ignore[attr-defined]
    crc = table_crc(tuple(Item(m.seq, m.frame, m.command, m.x, m.y, m.z) for m in back))
    assert agent.status().table_crc == crc
    since = ocu.mark()
    reported = ocu.named("TABLE_CRC")  # (asks for the whole report)
    assert reported is not None and int(reported) & 0xFFFFFFFF == crc
    got = ocu.expect("MISSION_CURRENT", since=since, timeout=2.0)
    assert got is not None and got[1].total == len(items) - 1


def _bad(ocu: TinyOcu, seq: int, **changes: float) -> list[object]:
    items = _items(ocu)
    m = items[seq]
    fields = {f: getattr(m, f) for f in m.fieldnames}  # type: ignore[attr-defined]
    fields.update(changes)
    items[seq] = M.MAVLink_mission_item_int_message(*(fields[f] for f in m.fieldnames))  # type: ignore[attr-defined]
    return items


@pytest.mark.parametrize(
    ("seq", "change", "code"),
    [
        (3, {"command": M.MAV_CMD_NAV_LOITER_UNLIM}, M.MAV_MISSION_UNSUPPORTED),
        (3, {"frame": M.MAV_FRAME_LOCAL_NED}, M.MAV_MISSION_UNSUPPORTED_FRAME),
        (5, {"x": 950_000_000}, M.MAV_MISSION_INVALID_PARAM5_X),
        (5, {"y": -1_900_000_000}, M.MAV_MISSION_INVALID_PARAM6_Y),
        (2, {"z": math.inf}, M.MAV_MISSION_INVALID_PARAM7),
    ],
)
def test_a_bad_item_ends_the_upload_with_its_code_and_keeps_the_table(
    rig: tuple[Sitl, Agent, TinyOcu], seq: int, change: dict[str, float], code: int
) -> None:
    _, agent, ocu = rig
    assert ocu.upload(_items(ocu)) == M.MAV_MISSION_ACCEPTED
    before = agent.status().table_crc
    assert ocu.upload(_bad(ocu, seq, **change)) == code
    assert agent.status().table_crc == before
    back = ocu.download()
    assert back is not None and len(back) == len(TABLE.items)


def test_mission_protocol_errors(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    _, _, ocu = rig

    def ack_after(msg: object, timeout: float = 1.0) -> int | None:
        since = ocu.mark()
        ocu.send(msg)
        got = ocu.expect("MISSION_ACK", since=since, timeout=timeout)
        return None if got is None else int(got[1].type)

    t = ocu.target
    assert ack_after(M.MAVLink_mission_count_message(t, AGENT, 10_000, 0)) == M.MAV_MISSION_NO_SPACE
    fence = M.MAV_MISSION_TYPE_FENCE
    assert (
        ack_after(M.MAVLink_mission_count_message(t, AGENT, 4, fence)) == M.MAV_MISSION_UNSUPPORTED
    )
    # an item ahead of the expected one: INVALID_SEQUENCE, and the upload goes on
    since = ocu.mark()
    ocu.send(M.MAVLink_mission_count_message(t, AGENT, len(TABLE.items), 0))
    assert ocu.expect("MISSION_REQUEST_INT", since=since, timeout=1.0, cond=lambda r: r.seq == 0)
    assert ack_after(_items(ocu)[3]) == M.MAV_MISSION_INVALID_SEQUENCE
    # silence: re-requested every 250 ms, cancelled after 1.5 s
    since = ocu.mark()
    got = ocu.expect("MISSION_ACK", since=since, timeout=3.0)
    assert got is not None and got[1].type == M.MAV_MISSION_OPERATION_CANCELLED
    asks = [h for h in ocu.messages("MISSION_REQUEST_INT") if h.t >= ocu.heard[since].t]
    assert len(asks) >= 4 and all(h.msg.seq == 0 for h in asks)


def test_a_table_that_does_not_fit_the_layout_is_invalid(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    ocu = rig[2]
    ocu.configure(SWARM_K=3, SWARM_N=6)
    try:
        _, small = plan_and_table(n=3 * 2, k=3, **{"pads.offset_m": 20.0})
        short = table_items(small, ocu.target)[:-2]  # pads of drones 1 and 2 missing
        assert ocu.upload(short) == M.MAV_MISSION_INVALID
        ocu.configure(SWARM_N=9)  # the full G_6 table no longer fits G_9
        assert ocu.upload(_items(ocu)) == M.MAV_MISSION_INVALID
    finally:
        ocu.configure(SWARM_K=0, SWARM_N=0)


def test_clear_all_on_the_ground(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    _, agent, ocu = rig
    assert ocu.upload(_items(ocu)) == M.MAV_MISSION_ACCEPTED
    since = ocu.mark()
    ocu.send(M.MAVLink_mission_clear_all_message(ocu.target, AGENT, 0))
    got = ocu.expect("MISSION_ACK", since=since, timeout=1.0)
    assert got is not None and got[1].type == M.MAV_MISSION_ACCEPTED
    assert ocu.download() == []
    assert agent.status().table_items == 0


def test_upload_retries_and_duplicates_are_tolerated() -> None:
    """The server side alone, with a lossy 'link': duplicates and a lost final ACK."""
    sent: list[object] = []
    tables: list[object] = []
    server = MissionServer(
        send=sent.append, on_table=tables.append, check_table=lambda t: None,
        may_clear=lambda: True, notify=lambda s, t: None,
    )  # fmt: skip
    items = _items_for(1)
    count = M.MAVLink_mission_count_message(1, AGENT, len(items), 0)
    count._header = M.MAVLink_header(count.id, srcSystem=255, srcComponent=190)
    server.handle(count, 0.0)
    now = 0.0
    for it in items[:-1]:
        server.handle(it, now)
        server.handle(it, now)  # every item twice: duplicates are ignored
        now += 0.01
    server.handle(items[-1], now)
    acks = [m for m in sent if m.get_type() == "MISSION_ACK"]  # type: ignore[attr-defined]
    assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED]  # type: ignore[attr-defined]
    assert len(tables) == 1
    server.handle(items[-1], now)  # the GCS never heard the ACK and re-sends the last item
    acks = [m for m in sent if m.get_type() == "MISSION_ACK"]  # type: ignore[attr-defined]
    assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED] * 2  # type: ignore[attr-defined]


def _items_for(target: int) -> list[object]:
    items = table_items(TABLE, target)
    for m in items:
        m._header = M.MAVLink_header(m.id, srcSystem=255, srcComponent=190)  # type: ignore[attr-defined]
    return items


# ---------------------------------------------------------------------------- commands
def test_commands_get_honest_acks_on_the_ground(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    _, agent, ocu = rig
    ocu.configure(SWARM_K=0, SWARM_N=0)
    since = ocu.mark()
    assert ocu.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED
    why = ocu.expect("STATUSTEXT", since=since, timeout=1.0)
    assert why is not None and "SWARM_K" in why[1].text
    ocu.configure(SWARM_K=3, SWARM_N=6)
    ocu.send(M.MAVLink_mission_clear_all_message(ocu.target, AGENT, 0))
    time.sleep(0.2)
    since = ocu.mark()
    assert ocu.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED
    why = ocu.expect("STATUSTEXT", since=since, timeout=1.0)
    assert why is not None and "no waypoint table" in why[1].text
    assert ocu.command(M.MAV_CMD_DO_LAND_START) == M.MAV_RESULT_ACCEPTED  # stop: nothing flies
    assert ocu.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED  # already on the ground
    assert ocu.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_DENIED
    assert ocu.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
    since = ocu.mark()
    assert ocu.command(M.MAV_CMD_REQUEST_MESSAGE, 0) == M.MAV_RESULT_ACCEPTED
    assert ocu.expect("NAMED_VALUE_FLOAT", since=since, timeout=0.5) is not None
    assert ocu.command(M.MAV_CMD_REQUEST_MESSAGE, 33) == M.MAV_RESULT_DENIED
    assert agent.status().state is AgentState.IDLE
    ocu.configure(SWARM_K=0, SWARM_N=0)


# --------------------------------------------------------------------------------- CLI
@pytest.mark.parametrize(
    ("args", "says"),
    [
        ([], "--autopilot"),
        (["--autopilot", "udpout:127.0.0.1:31999", "--sysid", "0"], "--sysid"),
        (["--autopilot", "udpout:127.0.0.1:31999", "--id", "-1"], "--id"),
        (["--autopilot", "udpout:127.0.0.1:31999", "--config", "/no/such.toml"], "cannot read"),
        (["--autopilot", "udpout:127.0.0.1:x"], "cannot open autopilot connection"),
    ],
)
def test_cli_bad_input_is_one_clear_line(args: list[str], says: str) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "firmware_rules", *args], cwd=REPO, capture_output=True,
        text=True, timeout=30,
    )  # fmt: skip
    assert run.returncode == 2
    assert says in run.stderr and "Traceback" not in run.stderr


def test_cli_bad_config_names_the_parameter(tmp_path: Path) -> None:
    cfg = tmp_path / "agent.toml"
    cfg.write_text("SWARM_K = 3\nSWARM_RESERV = 0.3\n")
    run = subprocess.run(
        [sys.executable, "-m", "firmware_rules", "--autopilot", "udpout:127.0.0.1:31999",
         "--config", str(cfg)], cwd=REPO, capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert run.returncode == 2 and "SWARM_RESERV" in run.stderr and "Traceback" not in run.stderr


@pytest.mark.parametrize("kind", ["tcp", "udpin"])
def test_the_agent_runs_over_tcp_and_udpin_too(kind: str, tmp_path: Path) -> None:
    with (
        sitl_process(vehicle_entries(TABLE, [0]), tmp_path, speedup=5.0) as sitl,
        bridge(kind, sitl.port(0, "companion")) as url,
        Agent(autopilot=url, swarm_id=2) as agent,
    ):
        ocu = TinyOcu(sitl.port(0), sitl.sysid(0))
        try:
            assert ocu.agent_state(timeout=5.0) == AgentState.IDLE
            assert ocu.named("SWARM_ID") == 2
            assert ocu.set_param("SWARM_K", 3) == 3.0
            assert ocu.upload(_items(ocu)) == M.MAV_MISSION_ACCEPTED
            assert agent.status().sysid == sitl.sysid(0) and agent.status().table_items == 16
        finally:
            ocu.close()
