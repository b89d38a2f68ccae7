"""One drone on real ArduCopter 4.5.5 SITL flies its whole cycle by rules 1-5 and lands at its
pad by energy: the agent on SERIAL1, ``ocu serve`` on SERIAL0, launched the moment the OCU
hears it (the agent must wait for the EKF by itself), with a battery for about one round."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from firmware_rules import Level, cycle
from ocu.config import load_mission
from ocu.planning.plan import build_plan
from ocu.planning.waypoint_table import WaypointTable, waypoint_table
from tests.ardupilot.ap_stack import Stack, ocu_on
from tests.ardupilot.conftest import TRIO, arducopters

#: the fixture flies longer than one test's default timeout (its waits are bounded)
pytestmark = pytest.mark.timeout(900)
#: the battery, in the simulator and as the agent reads it: enough for one round of the trio
#: mission with the reserve, not two (ArduCopter SITL's default one sends it home at once)
#: (measured here: a round of the trio mission takes 1.28 Ah, the way home 0.44 Ah; the
#: first decision's prior asks 2.2 Ah above the 20 % reserve, the later ones 1.9 Ah)
CAPACITY_AH = 3.8


def expected_arrivals(table: WaypointTable, drone: int, k: int, n: int, rounds: int) -> list[int]:
    """Table seqs reached by rules 1-5: i^1, ``rounds`` cycles back to i^1, then the pad."""
    route = cycle(drone_id=drone, k=k, n=n)
    seq = [table.low_seq(w.vertex) if w.level is Level.LOW else table.high_seq(w.vertex)
           for w in route]  # fmt: skip
    return [seq[0], *(seq[1:] + seq[:1]) * rounds, table.pad_seq(drone)]


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    work = tmp_path_factory.mktemp("ap_one")
    plan = build_plan(load_mission(TRIO))
    pad = plan.pads_geodetic()[0]
    params = {"SIM_BATT_CAP_AH": CAPACITY_AH, "BATT_CAPACITY": CAPACITY_AH * 1000.0}
    with (
        arducopters([(float(pad[0]), float(pad[1]))], work, params=params) as inst,
        ocu_on(inst, plan, TRIO, work) as stack,
    ):
        stack.wait("the OCU to hear the autopilot", lambda: stack.airframe(1), 30)
        agent = stack.start_agent(inst[0], "--id", "0")
        stack.wait("the OCU to hear the agent", lambda: stack.agent_heard(1), 30)
        r = stack.post("/api/commands/launch", {"drones": [0]})
        assert r.status_code == 200, r.text
        stack.wait(
            "the drone to land after its flight",
            lambda: "landed" in agent.states() or "aborted" in agent.states(),
            900,
        )
        # the agent's own log says so first; the OCU hears the disarm in the next HEARTBEAT
        # (1 Hz) and serves it from its read snapshot (0.25 s)
        stack.wait(
            "the OCU to hear the airframe disarmed",
            lambda: (af := stack.airframe(1)) is not None and not af["armed"],
            30,
        )
        yield stack


def test_it_flew_its_cycle_by_the_rules_and_landed_by_energy(flown: Stack) -> None:
    agent = flown.agents[1]
    states = agent.states()
    assert "aborted" not in states, agent.events("statustext")
    decisions = agent.events("decision")
    assert decisions and decisions[-1]["another_round"] is False
    rounds = int(decisions[-1]["rounds"])
    assert rounds >= 1, f"it went home before a whole round: {decisions}"
    table = waypoint_table(flown.plan)
    k, n = flown.plan.cells[0].k, flown.plan.cells[0].n
    arrivals = [int(e["seq"]) for e in agent.events("arrived") if e.get("kind") != "takeoff"]
    assert arrivals == expected_arrivals(table, 0, k, n, rounds)
    landed = [e for e in agent.events("state") if e["state"] == "landed"]
    assert landed and landed[-1]["reason"] == "energy"


def test_it_touched_down_on_its_pad(flown: Stack) -> None:
    af = flown.airframe(1)
    assert af is not None and not af["armed"]
    pad = flown.plan.pads_geodetic()[0]
    frame = flown.plan.frame
    here = frame.to_enu(af["lat"], af["lon"]) - frame.to_enu(float(pad[0]), float(pad[1]))
    n, e = float(here[1]), float(here[0])
    assert math.hypot(n, e) < 1.5, f"landed {math.hypot(n, e):.2f} m from its pad"


def test_it_waited_for_the_ekf_and_said_so(flown: Stack) -> None:
    agent = flown.agents[1]
    said = [str(e["text"]) for e in agent.events("statustext")]
    assert any("launch waits for" in t and "EKF" in t for t in said), said
    assert not any("refused to arm" in t for t in said), said


def test_the_ocu_set_the_telemetry_it_needs(flown: Stack) -> None:
    """ArduCopter streams nothing until asked: every figure here came because the OCU asked."""
    af = flown.airframe(1)
    assert af is not None
    assert af["lat"] is not None and af["gps_fix"] >= 3 and af["battery_pct"] is not None
    assert af["landed_state"] == 1  # EXTENDED_SYS_STATE: on the ground
    health = flown.get("/api/health")
    assert health["telemetry_hz"]["GLOBAL_POSITION_INT"] >= 4.0
