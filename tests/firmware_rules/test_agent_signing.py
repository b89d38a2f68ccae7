"""MAVLink 2 signing in the agent, over real UDP with ``python -m firmware_rules`` processes.

- A signing ``python -m sitl`` vehicle, a signing agent and a signing GCS: the agent takes its
  swarm ID by PARAM_SET, its table by the mission protocol, and flies.
- A third party that reaches the agent directly (the agent on ``udpin``, a test-side signing
  "autopilot" on the other end that passes anything on): unsigned, forged, spoofed and unknown
  frames change nothing and get no answer; the same frames signed with the key are obeyed.
- A bad key file is one clear line and exit status 2.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from agent_bench import SYSID, Bench, unknown_frame
from agent_helpers import (
    REPO,
    AgentProc,
    agent_process,
    agent_processes,
    expected_arrivals,
    free_base,
    plan_and_table,
    sitl_process,
    table_items,
    vehicle_entries,
    wait_until,
)
from agent_ocu import AGENT, TinyOcu
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules import AgentState

_, TABLE = plan_and_table()
PASSPHRASE = "circulant swarm test passphrase"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()  # what sitl and the agent make of it
WRONG = bytes(32)
S = AgentState


def test_a_signed_agent_takes_its_id_by_param_set_and_flies(tmp_path: Path) -> None:
    key_file = tmp_path / "swarm.key"
    key_file.write_text(PASSPHRASE + "\n")
    entries = vehicle_entries(TABLE, [1], signing_key=[PASSPHRASE], battery_wh=[60.0])
    params = {"SWARM_K": 3, "SWARM_N": 6}
    with (
        sitl_process(entries, tmp_path) as sitl,
        agent_processes(sitl, [None], tmp_path, params=params, signing_key=key_file) as agents,
    ):
        gcs = TinyOcu(sitl.port(0), sitl.sysid(0), key=KEY)
        plain = TinyOcu(sitl.port(0), sitl.sysid(0), sysid=254)
        try:
            assert gcs.agent_state(timeout=10.0) == S.IDLE
            hb = gcs.messages("HEARTBEAT")[-1].msg
            assert hb._signed and hb.get_srcSystem() == sitl.sysid(0)
            assert gcs.named("SWARM_ID") == -1  # no ID yet: not given on the command line
            assert gcs.set_param("SWARM_ID", 1) == 1.0
            assert gcs.upload(table_items(TABLE, gcs.target)) == M.MAV_MISSION_ACCEPTED
            # the unsigned GCS hears the swarm (nothing is encrypted) but commands nothing
            assert plain.command(M.MAV_CMD_MISSION_START, timeout=0.5) is None
            assert gcs.agent_state() == S.IDLE
            assert gcs.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
            assert gcs.wait_state({S.FLYING}, timeout=30.0) == S.FLYING
            first = expected_arrivals(TABLE, 1, 3, 6, rounds=1)[0]
            assert wait_until(lambda: agents[0].arrivals()[:1] == [first], 30.0, 0.1)
            assert all(h.msg._signed for h in gcs.messages("NAMED_VALUE_INT"))
        finally:
            gcs.close()
            plain.close()


# ------------------------------------------------------------------ a third party, directly
@pytest.fixture
def bench(tmp_path: Path) -> Iterator[tuple[Bench, AgentProc]]:
    key_file = tmp_path / "swarm.key"
    key_file.write_text(KEY.hex())  # 64 hex digits: the key itself
    cfg = tmp_path / "agent.json"
    cfg.write_text('{"SWARM_K": 3, "SWARM_N": 6}')
    port = free_base(1)
    url = f"udpin:127.0.0.1:{port}"
    args = ["--id", "0", "--config", str(cfg), "--signing-key", str(key_file)]
    with agent_process(url, tmp_path, "agent", *args) as agent:
        b = Bench(port, KEY)
        try:
            assert wait_until(lambda: b.since(0, "HEARTBEAT"), 10.0), "the agent never answered"
            yield b, agent
        finally:
            b.close()


def test_unsigned_forged_and_spoofed_input_is_ignored_and_signed_input_obeyed(
    bench: tuple[Bench, AgentProc],
) -> None:
    b, agent = bench
    gcs = b.codec(255, 190, KEY)
    plain = b.codec(250, 190, None)
    forged = b.codec(251, 190, WRONG)
    # the GCS's own identity, a wrong key and a far-future timestamp: with pymavlink's own
    # check this frame would move the GCS stream's timestamp a year ahead and lock it out
    spoofed = b.codec(255, 190, WRONG, stamp=int((time.time() - 1_420_070_400 + 3e7) * 1e5))
    stranger = b.codec(252, 190, KEY)  # a third party that has the key
    assert wait_until(lambda: b.state() == S.IDLE, 5.0)
    hb = b.expect("HEARTBEAT", 0, 1.0)
    assert hb is not None and hb._signed and hb.get_srcSystem() == SYSID  # learnt, signed
    assert b.upload(gcs, table_items(TABLE, SYSID)) == M.MAV_MISSION_ACCEPTED

    mark = b.mark()
    for mav in (plain, forged, spoofed):
        b.set_param(mav, "SWARM_ID", 2)
        b.command(mav, M.MAV_CMD_MISSION_START)
        b.send(mav, M.MAVLink_mission_clear_all_message(SYSID, AGENT, 0))
    b.send_raw(unknown_frame(251, 190))
    refused = 3 * 3 + 1
    time.sleep(0.5)
    assert b.param(gcs, "SWARM_ID") == 0.0  # read back, signed: unchanged
    assert not [p for p in b.since(mark, "PARAM_VALUE") if p.param_value == 2.0]
    assert b.acks(mark, M.MAV_CMD_MISSION_START) == []  # no answer to anyone
    assert b.since(mark, "MISSION_ACK") == []  # the table was not cleared ...
    assert b.state() == S.IDLE  # ... and the agent did not leave idle
    assert wait_until(lambda: [e["count"] for e in agent.events("refused")][-1:] == [refused], 3)

    # the same frames signed with the key are obeyed, whoever sends them
    mark = b.mark()
    b.set_param(stranger, "SWARM_ID", 2)
    assert b.expect("PARAM_VALUE", mark, 1.0, lambda p: p.param_id == "SWARM_ID") is not None
    assert b.param(gcs, "SWARM_ID") == 2.0
    b.command(stranger, M.MAV_CMD_MISSION_START)
    ack = b.expect("COMMAND_ACK", mark, 1.0, lambda a: a.command == M.MAV_CMD_MISSION_START)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (252, 190)
    assert b.state() == S.WAITING_GPS  # launched (this autopilot never gets a fix)
    # the spoofed frame did not lock the real GCS out: its commands still work
    mark = b.mark()
    b.command(gcs, M.MAV_CMD_DO_LAND_START)
    ack = b.expect("COMMAND_ACK", mark, 1.0, lambda a: a.command == M.MAV_CMD_DO_LAND_START)
    assert ack is not None and ack.target_system == 255
    assert wait_until(lambda: b.state() == S.IDLE, 3.0)  # stopped before takeoff
    assert [e["count"] for e in agent.events("refused")][-1] == refused  # nothing more


def test_a_replayed_signed_command_is_refused(bench: tuple[Bench, AgentProc]) -> None:
    b, agent = bench
    gcs = b.codec(255, 190, KEY)
    assert b.upload(gcs, table_items(TABLE, SYSID)) == M.MAV_MISSION_ACCEPTED
    launch = M.MAVLink_command_long_message(
        SYSID, AGENT, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0
    ).pack(gcs)
    stop = M.MAVLink_command_long_message(
        SYSID, AGENT, M.MAV_CMD_DO_LAND_START, 0, 0, 0, 0, 0, 0, 0, 0
    ).pack(gcs)
    mark = b.mark()
    b.send_raw(launch)
    assert b.expect("COMMAND_ACK", mark, 1.0, lambda a: a.command == M.MAV_CMD_MISSION_START)
    b.send_raw(stop)
    assert b.expect("COMMAND_ACK", mark, 1.0, lambda a: a.command == M.MAV_CMD_DO_LAND_START)
    assert wait_until(lambda: b.state() == S.IDLE, 3.0)  # launched, then stopped
    mark = b.mark()
    b.send_raw(launch)  # recorded off the air and sent again
    time.sleep(0.5)
    assert b.acks(mark, M.MAV_CMD_MISSION_START) == []
    assert b.state() == S.IDLE
    assert wait_until(lambda: [e["count"] for e in agent.events("refused")][-1:] == [1], 3.0)


# -------------------------------------------------------------------------------- CLI
@pytest.mark.parametrize(
    ("content", "says"),
    [(None, "cannot read the signing key"), ("  \n", "is empty")],
)
def test_cli_bad_signing_key_file_is_one_clear_line(
    tmp_path: Path, content: str | None, says: str
) -> None:
    key = tmp_path / "swarm.key"
    if content is not None:
        key.write_text(content)
    run = subprocess.run(
        [sys.executable, "-m", "firmware_rules", "--autopilot", "udpout:127.0.0.1:31999",
         "--signing-key", str(key)], cwd=REPO, capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and str(key) in lines[0], run.stderr
