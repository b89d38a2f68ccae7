"""Three airframes whose agents start with the wrong swarm IDs, different batteries and one
with slower motors: the OCU rebinds the IDs by PARAM_SET (as when a spare replaces a lost
drone), and each drone flies its new ID's cycle, decides from the energy it measured itself,
and lands at its new ID's pad — the smallest battery first."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from agent_flight import dist
from agent_helpers import (
    AgentProc,
    agent_processes,
    expected_arrivals,
    ocus,
    plan_and_table,
    sitl_process,
    table_items,
    vehicle_entries,
    wait_until,
)
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules import AgentState
from ocu.planning.waypoint_table import WaypointTable

K, N = 3, 6
RESERVE = 0.2
START_IDS = [0, 1, 2]  # what each agent is started with (--id)
NEW_IDS = [1, 2, 0]  # what the OCU binds each airframe to
BATTERY_WH = [20.0, 31.0, 14.8]  # ID 1 normal, ID 2 slow with a big battery, ID 0 small
SPEED_H = [10.0, 6.0, 10.0]
SPEED_UP = [2.5, 1.8, 2.5]


@dataclass
class Fleet:
    table: WaypointTable
    agents: list[AgentProc]
    final: list[dict[str, Any]]
    reported_ids: list[float | None]


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    tmp: Path = tmp_path_factory.mktemp("fleet")
    _, table = plan_and_table()
    entries = vehicle_entries(
        table, NEW_IDS, battery_wh=BATTERY_WH, speed_h=SPEED_H, speed_up=SPEED_UP
    )
    with (
        sitl_process(entries, tmp) as sitl,
        agent_processes(sitl, START_IDS, tmp, params={"SWARM_RESERVE": RESERVE}) as agents,
        ocus(sitl, 3) as links,
    ):
        for o, new_id in zip(links, NEW_IDS, strict=True):
            assert o.agent_state(timeout=10.0) == AgentState.IDLE
            o.configure(SWARM_K=K, SWARM_N=N, SWARM_ID=new_id)
            assert o.upload(table_items(table, o.target)) == M.MAV_MISSION_ACCEPTED
        reported = [o.named("SWARM_ID") for o in links]
        for o in links:
            assert o.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        landed = lambda a: any(e["state"] == "landed" for e in a.events("state"))  # noqa: E731
        assert wait_until(lambda: all(landed(a) for a in agents), 120.0, 0.1), "not all landed"
        final = [sitl.control(cmd="state", sysid=sitl.sysid(v)) for v in range(3)]
        yield Fleet(table, agents, final, reported)


def _rounds(agent: AgentProc) -> int:
    return int(agent.events("decision")[-1]["rounds"])


def _landed_at(agent: AgentProc) -> float:
    return float(next(e["t"] for e in agent.events("state") if e["state"] == "landed"))


def test_each_airframe_flies_the_cycle_of_its_new_id(fleet: Fleet) -> None:
    assert fleet.reported_ids == [float(i) for i in NEW_IDS]
    for v, new_id in enumerate(NEW_IDS):
        agent = fleet.agents[v]
        want = expected_arrivals(fleet.table, new_id, K, N, rounds=_rounds(agent))
        assert agent.arrivals() == want, f"airframe {v} (ID {new_id})"
        pad = fleet.table.items[fleet.table.pad_seq(new_id)]
        truth = fleet.final[v]
        assert not truth["armed"] and not truth["airborne"]
        assert dist((truth["lat"], truth["lon"], 0.0), (pad.lat, pad.lon, 0.0)) < 2.0


def test_the_smaller_battery_lands_earlier(fleet: Fleet) -> None:
    small, normal = fleet.agents[NEW_IDS.index(0)], fleet.agents[NEW_IDS.index(1)]
    assert _rounds(small) < _rounds(normal)
    assert _landed_at(small) < _landed_at(normal)
    assert _rounds(small) >= 1


def test_every_drone_decides_from_its_own_measured_energy(fleet: Fleet) -> None:
    per_round_wh = []
    for v, agent in enumerate(fleet.agents):
        decisions = agent.events("decision")
        assert [d["another_round"] for d in decisions[:-1]] == [True] * (len(decisions) - 1)
        last = decisions[-1]
        assert not last["another_round"] and last["have"] < last["need"]
        assert agent.events("state")[-1]["reason"] == "energy"
        left = fleet.final[v]["battery"]["remaining_pct"] / 100.0
        assert left >= RESERVE, f"airframe {v} landed with {left:.0%}"
        measured = [d["round"] for d in decisions if d["rounds"] >= 1]
        per_round_wh.append(max(measured) * BATTERY_WH[v])
    slow = NEW_IDS.index(2)
    fast = [v for v in range(3) if v != slow]
    # the slow airframe measured a dearer round than the other two, in Wh
    assert all(per_round_wh[slow] > per_round_wh[v] * 1.05 for v in fast), per_round_wh
