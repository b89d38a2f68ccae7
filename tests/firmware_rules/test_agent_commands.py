"""The operator's commands in flight, on one drone (agent in-process via the Python API, vehicle
in a ``python -m sitl`` process): stop, return-now, land-now, an autopilot taken out of the
agent's hands, layout parameters locked in flight, and a launch refused for a low battery."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from agent_flight import dist
from agent_helpers import (
    Sitl,
    expected_arrivals,
    plan_and_table,
    sitl_process,
    table_items,
    vehicle_entries,
    wait_until,
)
from agent_ocu import TinyOcu
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules import Agent, AgentState

_, TABLE = plan_and_table()
S = AgentState
LOITER = 5


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Sitl, Agent, TinyOcu]]:
    tmp: Path = tmp_path_factory.mktemp("commands")
    with sitl_process(vehicle_entries(TABLE, [0], battery_wh=[60.0]), tmp) as sitl:
        agent = Agent(
            autopilot=f"udpout:127.0.0.1:{sitl.port(0, 'companion')}", swarm_id=0,
            params={"SWARM_K": 3, "SWARM_N": 6}, log_path=tmp / "agent.jsonl",
        )  # fmt: skip
        ocu = TinyOcu(sitl.port(0), sitl.sysid(0))
        with agent:
            assert ocu.agent_state(timeout=10.0) == S.IDLE
            assert ocu.upload(table_items(TABLE, ocu.target)) == M.MAV_MISSION_ACCEPTED
            yield sitl, agent, ocu
        ocu.close()


def _launch(agent: Agent, ocu: TinyOcu, sitl: Sitl) -> int:
    """Launch and wait until the drone flies a cycle leg; the index of its first event."""
    if agent.status().state is S.LANDED:
        sitl.control(cmd="recharge", sysid=1)
        assert wait_until(lambda: (agent.status().energy_left or 0.0) > 0.95, 5.0)
    start = len(agent.events())
    assert ocu.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    assert wait_until(lambda: agent.status().leg_kind == "cycle", 30.0)
    return start


def _landed(agent: Agent) -> bool:
    return wait_until(lambda: agent.status().state is S.LANDED, 60.0)


def _pad_distance(sitl: Sitl) -> float:
    truth = sitl.control(cmd="state", sysid=1)
    pad = TABLE.items[TABLE.pad_seq(0)]
    return dist((truth["lat"], truth["lon"], 0.0), (pad.lat, pad.lon, 0.0))


def test_stop_lands_at_the_pad_on_the_next_pass_home(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    sitl, agent, ocu = rig
    start = _launch(agent, ocu, sitl)
    # in flight: launch again is idempotent; layout parameters are locked
    assert ocu.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    assert ocu.set_param("SWARM_ID", 1) == 0.0
    assert ocu.set_param("SWARM_RESERVE", 0.25) == pytest.approx(0.25)  # policy may change
    assert ocu.command(M.MAV_CMD_DO_LAND_START) == M.MAV_RESULT_ACCEPTED
    assert ocu.named("STOP_PEND") == 1
    assert _landed(agent)
    events = agent.events()[start:]
    arrivals = [e["seq"] for e in events if e["event"] == "arrived"]
    assert arrivals == expected_arrivals(TABLE, 0, 3, 6, rounds=1)
    decision = [e for e in events if e["event"] == "decision"][-1]
    assert decision["stop"] and not decision["another_round"]
    assert agent.status().reason == "stop" and _pad_distance(sitl) < 2.0
    assert ocu.set_param("SWARM_RESERVE", 0.2) == pytest.approx(0.2)


def test_return_now_leaves_the_leg_and_lands_at_the_pad(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    sitl, agent, ocu = rig
    start = _launch(agent, ocu, sitl)
    leg = agent.status()
    assert ocu.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    assert agent.status().state is S.RETURNING
    assert _landed(agent)
    events = agent.events()[start:]
    kinds = [e["kind"] for e in events if e["event"] == "leg"]
    assert kinds[-1] == "return_now" and "return" not in kinds
    arrivals = [e["seq"] for e in events if e["event"] == "arrived"]
    assert leg.leg_to not in arrivals[1:] and arrivals[-1] == TABLE.pad_seq(0)
    assert agent.status().reason == "return_now" and _pad_distance(sitl) < 2.0


def test_land_now_lands_where_it_is(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    sitl, agent, ocu = rig
    _launch(agent, ocu, sitl)
    assert wait_until(lambda: _pad_distance(sitl) > 30.0, 20.0)
    assert ocu.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    assert ocu.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED  # a retry: same answer
    assert _landed(agent)
    assert agent.status().reason == "land_now" and _pad_distance(sitl) > 20.0
    assert ocu.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_DENIED  # on the ground


def test_hands_off_when_the_autopilot_leaves_guided(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    sitl, agent, ocu = rig
    _launch(agent, ocu, sitl)
    ocu.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER, comp=1)
    assert wait_until(lambda: agent.status().state is S.OVERRIDE, 5.0)
    assert ocu.wait_state({int(S.OVERRIDE)}, 3.0) == S.OVERRIDE
    assert ocu.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert ocu.command(M.MAV_CMD_DO_LAND_START) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert sitl.control(cmd="state", sysid=1)["mode"] == "LOITER"  # the agent did not fight
    assert ocu.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    assert _landed(agent)


def test_a_launch_with_too_little_battery_is_denied(rig: tuple[Sitl, Agent, TinyOcu]) -> None:
    sitl, agent, ocu = rig
    assert agent.status().state is S.LANDED
    sitl.control(cmd="battery", sysid=1, to_percent=24.0)
    assert wait_until(lambda: (agent.status().energy_left or 1.0) < 0.25, 5.0)
    since = ocu.mark()
    assert ocu.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED
    why = ocu.expect("STATUSTEXT", since=since, timeout=1.0)
    assert why is not None and "battery" in why[1].text
    assert agent.status().state is S.LANDED
