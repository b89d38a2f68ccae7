"""Three drones and a spare on real ArduCopter 4.5.5 SITL, flown by ``ocu serve`` through REST:
telemetry the OCU asked for, the table pushed and read back (from the agents, and from the
autopilot's own mission), launches on the schedule, a vertex edit adopted at the next leg
boundary, a killed drone replaced by the spare, land-now braking on its leg, STOP lands all."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from ocu.config import load_mission
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, push_and_verify
from ocu.planning.plan import Plan, build_plan
from ocu.planning.waypoint_table import waypoint_table
from tests.ardupilot.ap_stack import Stack, ocu_on
from tests.ardupilot.conftest import SPEEDUP, TRIO, arducopters

#: the fixture flies longer than one test's default timeout (its waits are bounded)
pytestmark = pytest.mark.timeout(900)
BATTERY = {"SIM_BATT_CAP_AH": 30.0, "BATT_CAPACITY": 30000.0}  # many rounds
SPARE = 4  #: the spare's system id; it stands on drone 2's pad


def _homes(plan: Plan) -> list[tuple[float, float]]:
    pads = plan.pads_geodetic()
    return [(float(pads[g][0]), float(pads[g][1])) for g in (0, 1, 2, 2)]


@pytest.fixture(scope="module")
def trio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    work = tmp_path_factory.mktemp("ap_trio")
    plan = build_plan(load_mission(TRIO))
    with (
        arducopters(_homes(plan), work, params=BATTERY) as inst,
        ocu_on(inst, plan, TRIO, work, lost_after_s=5.0) as stack,
    ):
        stack.wait("the OCU to hear 4 autopilots", lambda: len(stack.fleet()) == 4, 30)
        for i in inst:
            stack.start_agent(i)  # no --id: the OCU gives each its identity
        stack.wait(
            "the OCU to hear 4 agents", lambda: all(map(stack.agent_heard, (1, 2, 3, 4))), 30
        )
        yield stack


def _legs(stack: Stack, sysid: int) -> list[dict[str, Any]]:
    return stack.agents[sysid].events("leg")


def test_1_the_ocu_asked_for_the_telemetry_it_shows(trio: Stack) -> None:
    """ArduCopter's SRn_ rates are 0: nothing but HEARTBEAT comes unless the OCU asks."""

    def shown() -> bool:  # (the GPS fix itself comes ~10 simulated s after boot)
        return all(
            af["lat"] is not None and af["gps_fix"] >= 3 and af["battery_pct"] is not None
            and af["landed_state"] == 1
            for af in trio.fleet()
        )  # fmt: skip

    trio.wait("positions, fix, battery and landed state of every airframe", shown, 60)


def test_2_the_table_reads_back_from_the_autopilot_itself(trio: Stack) -> None:
    """A table uploaded to ArduCopter's own mission (frame 6) reads back in frame 3 with home in
    item 0: it still verifies (over tcp, the OCU's own MAVLink 2 codec)."""
    items = [Item(t.seq, t.lat, t.lon, t.alt) for t in waypoint_table(trio.plan).items]
    hub = LinkHub([trio.instances[0].url(2)], sysid=254).start()
    try:
        trio.wait("the link", lambda: 1 in hub.systems(), 30)
        assert push_and_verify(hub, 1, 1, items, home_replaced=True) > 0
    finally:
        hub.close()


def test_3_launch_on_the_schedule(trio: Stack) -> None:
    r = trio.post("/api/commands/launch")
    assert r.status_code == 200, r.text
    due = {s["drone"]: s["at"] for s in r.json()["scheduled"]}
    assert sorted(due) == [0, 1, 2]
    trio.wait("3 drones on their cycles", lambda: trio.states() == ["flying"] * 3, 400)
    launches = {e["drone"]: e["at"] for e in trio.events("launch") if e["drone"] is not None}
    for d, at in due.items():  # each sent at its slot (wall time; a slot is sim s / speed-up)
        assert at - 1.0 <= launches[d] <= at + 15.0, (d, at, launches[d])
    first = min(due.values())
    spacing = sorted(at - first for at in due.values())
    slots = trio.get("/api/plan")["schedule"]
    plan_spacing = sorted(x["launch_s"] / SPEEDUP for x in slots)
    assert spacing == pytest.approx(plan_spacing, abs=0.5)
    for sysid in (1, 2, 3):  # the OCU prepared each with its own identity and table
        table = trio.agents[sysid].events("table")
        assert table, f"airframe {sysid} never got a table"


def test_4_a_vertex_edit_is_adopted_at_the_next_leg_boundary(trio: Stack) -> None:
    v2 = trio.get("/api/plan")["cells"][0]["vertices"][2]
    new_lat = v2["lat"] + 1e-5
    before = {s: len(_legs(trio, s)) for s in (1, 2, 3)}
    r = trio.post("/api/plan/cells/0/vertices/2", {"lat": new_lat, "lon": v2["lon"]})
    assert r.status_code == 200 and r.json()["accepted"], r.text
    table = waypoint_table(build_plan(load_mission(TRIO)))
    seqs = {table.low_seq(2), table.high_seq(2)}

    def adopted(sysid: int) -> bool:
        return any(e["event"] == "table_adopted" for e in trio.agents[sysid].events())

    trio.wait("every drone to adopt the edit", lambda: all(map(adopted, (1, 2, 3))), 200)
    for s in (1, 2, 3):
        events = trio.agents[s].events()
        at = next(i for i, e in enumerate(events) if e["event"] == "table_adopted")
        assert events[at - 1]["event"] in ("arrived", "decision"), events[at - 1]  # a boundary
        assert len(_legs(trio, s)) > before[s]

    def flew_new(sysid: int) -> bool:
        return any(
            e["to_seq"] in seqs and e["target"][0] == pytest.approx(new_lat, abs=2e-7)
            for e in _legs(trio, sysid)[before[sysid] :]
        )

    trio.wait("a leg to the moved vertex", lambda: any(map(flew_new, (1, 2, 3))), 200)


def test_5_a_killed_drone_is_replaced_by_the_spare(trio: Stack) -> None:
    trio.instances[2].proc.kill()  # drone 2's autopilot (sysid 3) dies in the air
    trio.instances[2].proc.wait()
    trio.wait("drone 2 marked lost", lambda: trio.drone(2)["airframe"]["lost"], 60)
    r = trio.post("/api/commands/replace", {"drone": 2, "sysid": SPARE})
    assert r.status_code == 200, r.text
    # /api/drones is a snapshot (0.25 s): until it is remade it shows drone 2 on the lost
    # airframe, whose last state was "flying" too, so wait for the spare itself
    trio.wait("the spare flying as drone 2", lambda: (af := trio.drone(2)["airframe"])["sysid"]
              == SPARE and af["agent"]["state"] == "flying", 300)  # fmt: skip
    trio.wait(  # its agent says its swarm ID in its own time (a NAMED_VALUE after the state)
        "the spare reporting swarm ID 2",
        lambda: trio.drone(2)["airframe"]["agent"]["swarm_id"] == 2, 30,
    )  # fmt: skip


def test_6_land_now_brakes_on_its_leg(trio: Stack) -> None:
    """Land-now mid-leg: the drone brakes along its leg (no corridor alarm), then lands."""
    trio.wait("drone 0 mid-way on a cycle leg", lambda: _mid_leg(trio, 1), 120)
    since = time.time()
    r = trio.post("/api/commands/land-now", {"drones": [0]})
    assert r.status_code == 200 and r.json()["results"]["0"] == "MAV_RESULT_ACCEPTED", r.text
    trio.wait("drone 0 landed", lambda: "landed" in trio.agents[1].states(), 300)
    agent = trio.agents[1]
    assert agent.events("braking"), agent.events("leg")[-3:]
    landed = [e for e in agent.events("state") if e["state"] == "landed"]
    assert landed[-1]["reason"] == "land_now", landed
    raised = [
        e for e in trio.events("corridor")
        if e["sysid"] == 1 and e["at"] >= since and e["data"]["raised"]
    ]  # fmt: skip
    assert not raised, raised


def test_7_stop_lands_every_drone_at_its_pad(trio: Stack) -> None:
    r = trio.post("/api/commands/stop")
    assert r.status_code == 200, r.text
    for sysid in (2, SPARE):
        trio.wait(
            f"airframe {sysid} landed", lambda s=sysid: "landed" in trio.agents[s].states(), 400
        )
        landed = [e for e in trio.agents[sysid].events("state") if e["state"] == "landed"]
        assert landed[-1]["reason"] == "stop"


def _mid_leg(stack: Stack, sysid: int) -> bool:
    """On a cycle leg for 8 simulated seconds, with at least 8 more to fly at its cruise speed
    (a leg nearly flown is done before a command reaches the agent: nothing to brake along)."""
    legs = _legs(stack, sysid)
    if not legs or legs[-1]["kind"] != "cycle":
        return False
    leg = legs[-1]
    frame = stack.plan.frame
    a, b = (frame.to_enu(p[0], p[1]) for p in (leg["start"], leg["target"]))
    length = math.dist((*a[:2], leg["start"][2]), (*b[:2], leg["target"][2]))
    flown_s = (time.time() - float(leg["t"])) * SPEEDUP
    return flown_s > 8.0 and length / float(leg["cruise"]) - flown_s > 8.0
