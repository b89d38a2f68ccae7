"""Three agents (real processes) fly G_6(1,2) through three ``python -m sitl`` vehicles.

One flight, recorded, then checked from several sides: every drone flies two rounds and
lands by energy at its pad; the waypoints each flew (its onboard log, and independently the
autopilot's telemetry) are exactly what rules 1-5 prescribe; an edited table pushed
mid-flight is adopted only at a leg boundary; the autopilots' targets stay on the planned legs
(the reference the agent streams); and cutting one drone's OCU link for more than a round
changes nothing in its flight.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from agent_flight import (
    EARTH_R,
    dist,
    is_subsequence,
    positions,
    visits,
    waypoint_points,
)
from agent_helpers import (
    AgentProc,
    agent_processes,
    expected_arrivals,
    mission,
    ocus,
    plan_and_table,
    sitl_process,
    table_items,
    vehicle_entries,
    wait_until,
)
from agent_ocu import Heard
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules import AgentState
from ocu.planning.waypoint_table import WaypointTable, waypoint_table

K, N = 3, 6
CAPACITY_WH = 20.0  # two rounds of this plan, then the reserve forbids a third
RESERVE = 0.2
RADIUS = 2.0
MOVED_VERTEX = 3  # 3^1 is drone 0's, 3^2 drone 2's
CUT_DRONE = 1
CUT_ARRIVALS = 5  # waypoints the cut-off drone reaches while cut: more than a round (4 legs)


@dataclass
class Flown:
    old: WaypointTable
    new: WaypointTable
    agents: list[AgentProc]
    heard: list[list[Heard]]
    final: list[dict[str, Any]]
    push_leg: dict[str, Any]  #: drone 0's leg in progress when the new table was pushed
    cut: tuple[float, float]


def _arrivals_at(agent: AgentProc) -> list[float]:
    return [float(e["t"]) for e in agent.events("arrived")]


def _last_leg(agent: AgentProc) -> dict[str, Any] | None:
    legs = agent.events("leg")
    return legs[-1] if legs else None


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flown]:
    tmp: Path = tmp_path_factory.mktemp("flight")
    plan, old = plan_and_table()
    lat, lon = plan.vertex_latlon(0)[MOVED_VERTEX]
    new = waypoint_table(plan.with_vertex(0, MOVED_VERTEX, float(lat) - 0.00009, float(lon)))
    entries = vehicle_entries(old, [0, 1, 2], battery_wh=[CAPACITY_WH] * 3)
    with (
        sitl_process(entries, tmp) as sitl,
        agent_processes(sitl, [0, 1, 2], tmp, params={"SWARM_RESERVE": RESERVE}) as agents,
        ocus(sitl, 3) as links,
    ):
        for o in links:
            assert o.agent_state(timeout=10.0) == AgentState.IDLE
            o.configure(SWARM_K=K, SWARM_N=N)
            items = table_items(old, o.target)
            assert o.upload(items) == M.MAV_MISSION_ACCEPTED
            back = o.download()
            assert back is not None and [(m.x, m.y, m.z) for m in back] == [
                (m.x, m.y, m.z) for m in items
            ]
            # the autopilot streams nothing a ground station does not ask for (as ArduCopter)
            assert o.request_interval(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000) == 0
        for o in links:
            assert o.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        # push the edited table while drone 0 is on its way to the vertex that moves
        target_seq = old.low_seq(MOVED_VERTEX)
        assert wait_until(
            lambda: (_last_leg(agents[0]) or {}).get("to_seq") == target_seq, 30, 0.005
        )
        # simulated time stands still for the push: on a busy machine drone 0 could otherwise
        # finish its leg first (this once raced the wall clock)
        sitl.control(cmd="pause", paused=True)
        push_leg = _last_leg(agents[0])
        assert links[0].upload(table_items(new, links[0].target)) == M.MAV_MISSION_ACCEPTED
        assert _last_leg(agents[0]) == push_leg, "drone 0 finished the leg before the push"
        sitl.control(cmd="pause", paused=False)
        for o in links[1:]:
            assert o.upload(table_items(new, o.target)) == M.MAV_MISSION_ACCEPTED
        # cut one drone's OCU link for more than a round (its arrivals say when: not the clock)
        cut_from = time.time()
        sitl.control(cmd="link", sysid=sitl.sysid(CUT_DRONE), link="gcs", cut=True)
        since = lambda: sum(t > cut_from for t in _arrivals_at(agents[CUT_DRONE]))  # noqa: E731
        assert wait_until(lambda: since() >= CUT_ARRIVALS, 90.0, 0.05), "no round while cut"
        sitl.control(cmd="link", sysid=sitl.sysid(CUT_DRONE), link="gcs", cut=False)
        cut = (cut_from, time.time())
        landed = lambda a: any(e["state"] == "landed" for e in a.events("state"))  # noqa: E731
        assert wait_until(lambda: all(landed(a) for a in agents), 90.0, 0.1), "not all landed"
        time.sleep(0.3)
        final = [sitl.control(cmd="state", sysid=sitl.sysid(v)) for v in range(3)]
        yield Flown(old, new, agents, [o.heard for o in links], final, push_leg, cut)


# ----------------------------------------------------------------------------- checks
def test_three_drones_fly_two_rounds_each_and_land_by_energy_at_their_pads(flown: Flown) -> None:
    for i, agent in enumerate(flown.agents):
        decisions = agent.events("decision")
        assert [d["another_round"] for d in decisions] == [True, True, False], f"drone {i}"
        assert decisions[-1]["rounds"] == 2
        states = [e["state"] for e in agent.events("state")]
        assert states[-3:] == ["returning", "landing", "landed"]
        assert agent.events("state")[-1]["reason"] == "energy"
        truth = flown.final[i]
        assert not truth["armed"] and not truth["airborne"]
        pad = flown.old.items[flown.old.pad_seq(i)]
        assert dist((truth["lat"], truth["lon"], 0.0), (pad.lat, pad.lon, 0.0)) < 2.0
        left = truth["battery"]["remaining_pct"] / 100.0
        assert RESERVE <= left < decisions[-1]["need"], f"drone {i} landed with {left:.0%}"


def test_each_drone_reached_exactly_the_waypoints_of_rules_1_to_5(flown: Flown) -> None:
    for i, agent in enumerate(flown.agents):
        assert agent.arrivals() == expected_arrivals(flown.old, i, K, N, rounds=2), f"drone {i}"
        rules = [e["rule"] for e in agent.events("leg")]
        assert rules[0] == 1 and rules[-1] == 5  # launch, cycle legs by rules 2-4, return
        assert set(rules[1:-1]) <= {2, 3, 4}


def test_the_autopilots_telemetry_shows_the_same_waypoint_sequence(flown: Flown) -> None:
    for i in range(3):
        points = waypoint_points([flown.old, flown.new], i)
        seen = visits(positions(flown.heard[i]), points, RADIUS + 0.5)
        want = [flown.old.pad_seq(i), *expected_arrivals(flown.old, i, K, N, rounds=2)]
        if i == CUT_DRONE:  # the OCU was blind for a while: what it saw is in order
            assert is_subsequence(seen, want) and len(seen) < len(want)
        else:
            assert seen == want, f"drone {i}"


def test_a_table_pushed_mid_leg_is_adopted_at_the_next_leg_boundary(flown: Flown) -> None:
    agent, leg = flown.agents[0], flown.push_leg
    seq = flown.old.low_seq(MOVED_VERTEX)
    old_p, new_p = flown.old.items[seq], flown.new.items[seq]
    assert dist((old_p.lat, old_p.lon, 0), (new_p.lat, new_p.lon, 0)) > 8.0
    assert leg["target"][:2] == pytest.approx([old_p.lat, old_p.lon], abs=1e-7)
    events = agent.events()
    i = next(k for k, e in enumerate(events) if e["event"] == "leg" and e == leg)
    kinds = ("arrived", "table_adopted", "table_deferred", "leg")
    after = [e for e in events[i + 1 :] if e["event"] in kinds]
    # it flew to the old point first; standing on the vertex that moved, it kept the old table
    # one more leg (adopting there would hop it to the new point on no leg), then adopted it
    assert [e["event"] for e in after[:5]] == [
        "arrived", "table_deferred", "leg", "arrived", "table_adopted",
    ]  # fmt: skip
    assert after[1]["seq"] == seq and after[1]["moved_m"] > 8.0
    assert after[2]["start"][:2] == pytest.approx([old_p.lat, old_p.lon], abs=1e-7)
    legs_to = [e for e in events[i + 1 :] if e["event"] == "leg" and e["to_seq"] == seq]
    assert legs_to and all(
        e["target"][:2] == pytest.approx([new_p.lat, new_p.lon], abs=1e-7) for e in legs_to
    )
    # the autopilot's telemetry: drone 0 went to the old point, later to the new one;
    # drone 2 (which flies 3^2) only ever to the new 3^2 after the push
    samples = positions(flown.heard[0])
    near = lambda s, p: dist((s.lat, s.lon, s.alt), (p.lat, p.lon, p.alt)) <= RADIUS + 0.5  # noqa: E731
    t_old = [s.t for s in samples if near(s, old_p)]
    t_new = [s.t for s in samples if near(s, new_p)]
    assert t_old and t_new and max(t_old) < min(t_new)
    high = flown.old.high_seq(MOVED_VERTEX)
    adopted = [e["t"] for e in flown.agents[2].events("table_adopted")]
    late = [s for s in positions(flown.heard[2]) if adopted and s.t > adopted[0]]
    assert any(near(s, flown.new.items[high]) for s in late)
    assert not any(near(s, flown.old.items[high]) for s in late)


def _local(lat: float, lon: float, alt: float, origin: tuple[float, float]) -> np.ndarray:
    """North, east, up metres from ``origin`` (the equirectangular plane ``dist`` uses)."""
    north = math.radians(lat - origin[0]) * EARTH_R
    east = math.radians(lon - origin[1]) * EARTH_R * math.cos(math.radians(origin[0]))
    return np.array([north, east, alt])


def _planned_legs(table: WaypointTable, drone: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every straight leg drone ``drone`` may fly in this table (launch, cycle, return), in
    metres around its pad, altitudes relative to home."""
    pad = table.items[table.pad_seq(drone)]
    origin = (pad.lat, pad.lon)
    low = table.items[table.low_seq(drone)].alt - pad.alt
    above_pad = _local(pad.lat, pad.lon, low, origin)
    seqs = expected_arrivals(table, drone, K, N, rounds=1)  # i^1 ... i^1, pad
    pts = [
        _local(it.lat, it.lon, it.alt - pad.alt, origin)
        for it in (table.items[q] for q in seqs[:-1])
    ]
    legs = [(above_pad, pts[0]), (pts[0], above_pad)]
    legs += list(itertools.pairwise(pts))
    return legs


def _off_line(p: np.ndarray, legs: list[tuple[np.ndarray, np.ndarray]]) -> float:
    best = math.inf
    for a, b in legs:
        ab = b - a
        u = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(p - a - u * ab)))
    return best


def test_the_flown_track_stays_on_the_planned_legs(flown: Flown) -> None:
    """The agent streams its autopilot a reference on the planned segment (the tracking the
    certificate's corridor assumes): every position the autopilot reported in flight lies
    within the mission's corridor of one of the drone's planned legs, old table or new."""
    corridor = mission().corridor_m
    for i in range(3):
        pad = flown.old.items[flown.old.pad_seq(i)]
        low = flown.old.items[flown.old.low_seq(i)].alt - pad.alt
        legs = _planned_legs(flown.old, i) + _planned_legs(flown.new, i)
        seen = [_local(p.lat, p.lon, p.alt, (pad.lat, pad.lon)) for p in positions(flown.heard[i])]
        flying = [p for p in seen if p[2] > low - 0.5]  # not the climb or the landing
        assert len(flying) > 100, f"drone {i}: too few positions heard"
        worst = max(_off_line(p, legs) for p in flying)
        assert worst <= corridor, f"drone {i}: {worst:.2f} m off its planned legs"


def test_an_ocu_link_cut_changes_nothing_in_the_flight(flown: Flown) -> None:
    agent = flown.agents[CUT_DRONE]
    start, end = flown.cut
    arrived = [e["t"] for e in agent.events("arrived")]
    assert sum(start < t < end for t in arrived) >= 4  # a whole round flown while cut off
    heard = [h for h in flown.heard[CUT_DRONE] if start + 0.2 < h.t < end - 0.1]
    assert heard == []  # the OCU really heard nothing
    assert any(h.t > end for h in flown.heard[CUT_DRONE] if h.msg.get_srcComponent() == 191)
    assert agent.arrivals() == expected_arrivals(flown.old, CUT_DRONE, K, N, rounds=2)
    assert [d["another_round"] for d in agent.events("decision")] == [True, True, False]


def test_the_ocu_hears_every_waypoint_reached_and_the_state_changes(flown: Flown) -> None:
    for i in (0, 2):  # the drones whose OCU link stayed up
        heard = flown.heard[i]
        reached = [h.msg.seq for h in heard if h.msg.get_type() == "MISSION_ITEM_REACHED"]
        assert reached == flown.agents[i].arrivals()
        states = [
            h.msg.custom_mode for h in heard
            if h.msg.get_type() == "HEARTBEAT" and h.msg.get_srcComponent() == 191
        ]  # fmt: skip
        changes = [s for k, s in enumerate(states) if k == 0 or states[k - 1] != s]
        assert changes[-4:] == [AgentState.FLYING, AgentState.RETURNING, AgentState.LANDING,
                                AgentState.LANDED]  # fmt: skip
        current = {h.msg.seq for h in heard if h.msg.get_type() == "MISSION_CURRENT"
                   and h.msg.get_srcComponent() == 191}  # fmt: skip
        assert current <= set(flown.agents[i].arrivals()) | {0}
