"""The soak report's figures, computed from synthetic ground truth whose answers are known."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ocu.config import load_mission
from ocu.planning.plan import build_plan
from ocu.planning.waypoint_table import waypoint_table
from ocu.safety.route import Routes
from ocu.soak.corridor import LegRecord, cross_track, read_legs
from ocu.soak.revisit import coverage_after, revisit_gaps, steady_gaps, visit_times
from ocu.soak.separation import closest_approach, min_separation, time_within
from ocu.soak.truth import COLUMNS, Truth, load_truth

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
CELLS = EXAMPLE.with_name("cells25.toml")
coord = st.floats(-500, 500, allow_nan=False)
vec = st.tuples(coord, coord, coord)


@settings(max_examples=300, deadline=None)
@given(vec, vec)
def test_closest_approach_is_the_minimum_over_the_interval(d0: tuple, d1: tuple) -> None:
    a, b = np.array([d0]), np.array([d1])
    got, u = closest_approach(a, b)
    dense = np.linalg.norm(a + np.linspace(0, 1, 4001)[:, None] * (b - a), axis=1)
    assert got[0] <= dense.min() + 1e-9  # never above any sampled distance
    assert got[0] >= dense.min() - (np.linalg.norm(b - a) / 4000 + 1e-9)  # and the true minimum
    assert 0.0 <= u[0] <= 1.0


@settings(max_examples=300, deadline=None)
@given(vec, vec, st.floats(0.1, 400))
@example((0.0, 7.158004758210444e-21, 1.0), (0.0, 0.0, 1.0), 1.0)  # at r all along, hardly moving
def test_time_within_matches_dense_sampling(d0: tuple, d1: tuple, r: float) -> None:
    a, b = np.array([d0]), np.array([d1])
    dense = np.linalg.norm(a + np.linspace(0, 1, 20001)[:, None] * (b - a), axis=1) < r
    assert abs(time_within(a, b, r)[0] - dense.mean()) < 2e-3


def _truth(sim: np.ndarray, pos: np.ndarray, airborne: np.ndarray | None = None) -> Truth:
    s, a = pos.shape[:2]
    up = np.ones((s, a), bool) if airborne is None else airborne
    return Truth(sim=sim, wall=sim + 1000.0, sysids=tuple(range(1, a + 1)), pos=pos,
                 airborne=up, alive=np.ones((s, a), bool))  # fmt: skip


def test_min_separation_finds_a_crossing_between_samples() -> None:
    # two drones cross at right angles 3 m apart in height; samples straddle the crossing
    sim = np.arange(0.0, 10.0, 1.3)
    pos = np.zeros((sim.size, 2, 3))
    pos[:, 0, 0] = -40 + 8 * sim  # east at 8 m/s, through x=0 at t=5
    pos[:, 1, 1] = -40 + 8 * sim  # north at 8 m/s
    pos[:, 1, 2] = 3.0
    sep = min_separation(_truth(sim, pos), required_m=5.0)
    assert abs(sep.min_m - 3.0) < 1e-9 and abs(sep.at_sim_s - 5.0) < 1e-9
    assert sep.pair == (1, 2)
    sampled = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1).min()
    assert sampled > 3.5  # the samples alone would have missed it
    assert abs(sep.pair_seconds_below - 2 * np.sqrt(16 / 128)) < 1e-9  # |d| < 5 m for 0.71 s
    # a pair with one drone on the ground does not count
    ground = np.ones((sim.size, 2), bool)
    ground[:, 1] = False
    assert min_separation(_truth(sim, pos, ground), 5.0).min_m == np.inf


def test_recording_round_trip_in_the_plan_frame(tmp_path: Path) -> None:
    plan = build_plan(load_mission(EXAMPLE))
    lat0, lon0 = plan.frame.lat0, plan.frame.lon0
    rows = []
    for s in range(3):
        for sysid, dlat in ((1, 0.0), (2, 0.001)):
            rows.append([5000.0 + s, 0.2 * s, sysid, lat0 + dlat, lon0, 30.0 + s, 1.0, 1.0])
    path = tmp_path / "truth.f8"
    data = np.array(rows, dtype="<f8").tobytes()
    path.write_bytes(data + data[:20])  # a torn last row (recorder killed mid-write)
    truth = load_truth(path, plan.frame)
    assert truth.samples == 3 and truth.sysids == (1, 2) and len(COLUMNS) == 8
    assert np.allclose(truth.pos[:, 0, :2], 0.0, atol=1e-6)
    assert abs(truth.pos[0, 1, 1] - 111.0) < 0.5  # 0.001 degree of latitude north
    assert np.allclose(truth.pos[:, 1, 2], [30.0, 31.0, 32.0])
    assert np.allclose(truth.sim_at_wall(np.array([5001.5])), [0.3])


def test_cross_track_against_the_reported_leg(tmp_path: Path) -> None:
    plan = build_plan(load_mission(EXAMPLE))
    routes = Routes.of(plan)
    a, b = np.array(routes.seq_points[1]), np.array(routes.seq_points[4])  # 0^1 -> 1^2 (a1 leg)
    sim = np.linspace(0.0, 20.0, 101)
    along = a + np.linspace(0, 1, sim.size)[:, None] * (b - a)
    side = np.cross(b - a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    off = np.where((sim > 8) & (sim < 12), 3.0, 0.5)  # 4 s at 3 m, else 0.5 m off the leg
    pos = (along + off[:, None] * side)[:, None, :]
    truth = _truth(sim, pos)
    log = tmp_path / "agent_1.flight.jsonl"
    log.write_text(
        json.dumps({"t": 999.0, "event": "leg", "from_seq": 1, "to_seq": 4, "rule": 3}) + "\n"
        + '{"t": 1000.5, "event": "arr'  # torn line
    )  # fmt: skip
    legs = read_legs(log)
    assert legs == [LegRecord(999.0, 1, 4, 3)]
    c = cross_track(truth, routes, {1: legs}, corridor_m=2.0)
    assert abs(c.max_m[1] - 3.0) < 1e-6
    assert 3.6 <= c.outside_s[1] <= 4.2
    assert c.unplanned_s[1] == 0.0
    # no leg reported yet: the whole flight is counted as unplanned, not as on track
    none = cross_track(truth, routes, {}, corridor_m=2.0)
    assert none.tracked_s[1] == 0.0 and none.unplanned_s[1] > 19.0


def test_a_spare_that_served_two_cells_is_judged_on_each_cells_table(tmp_path: Path) -> None:
    """Airframe 1 flies leg 0^1 -> 1^2 of cell 0, lands, and flies the same seqs of cell 1
    (swapped in there). Judged by the table its agent said it held, it is on track in both;
    by its last cell alone, the first flight begins hundreds of metres from "its" leg and goes
    unjudged (counted as a leg begun off its path)."""
    plan = build_plan(load_mission(CELLS))
    cells = [Routes.of(plan, c) for c in (0, 1)]
    sim = np.linspace(0.0, 20.0, 201)
    pos = np.zeros((sim.size, 1, 3))
    for c, sel in ((0, sim < 10.0), (1, sim >= 10.0)):
        a, b = np.array(cells[c].seq_points[1]), np.array(cells[c].seq_points[4])
        u = (sim[sel] - 10.0 * c) / 10.0
        pos[sel, 0] = a + u[:, None] * (b - a) + [0.3, 0.0, 0.0]
    log = tmp_path / "agent_1.flight.jsonl"
    crcs = [waypoint_table(plan, c).crc for c in (0, 1)]
    recs = [
        {"t": 998.0, "event": "table", "crc": crcs[0], "pending": False},
        {"t": 1000.0, "event": "leg", "from_seq": 1, "to_seq": 4, "rule": 3},
        {"t": 1009.9, "event": "state", "state": "landed"},
        {"t": 1009.95, "event": "table", "crc": crcs[1], "pending": False},
        {"t": 1010.0, "event": "leg", "from_seq": 1, "to_seq": 4, "rule": 3},
    ]
    log.write_text("".join(json.dumps(r) + "\n" for r in recs))
    legs = read_legs(log)
    assert [leg.crc for leg in legs if leg.from_seq >= 0] == crcs
    by_table = dict(zip(crcs, cells, strict=True))
    judged = cross_track(_truth(sim, pos), {1: cells[1]}, {1: legs}, 2.0, by_table=by_table)
    assert judged.max_m[1] < 0.31 and judged.inside()
    assert judged.tracked_s[1] > 19.0 and judged.off_start_s.get(1, 0.0) == 0.0
    last_only = cross_track(_truth(sim, pos), {1: cells[1]}, {1: legs}, 2.0)
    assert last_only.off_start_s[1] > 9.0  # the defect this guards against


def test_visits_gaps_and_coverage_after_a_loss() -> None:
    plan = build_plan(load_mission(EXAMPLE))
    cell = plan.cells[0]
    sim = np.arange(0.0, 400.0, 0.5)
    pos = np.zeros((sim.size, 1, 3))
    pos[:, 0, 2] = 60.0  # mid-air between L and H: near no waypoint...
    low0 = cell.low_point(0)
    for t in (10.0, 110.0, 310.0):  # ... except three passes over vertex 0's low waypoint
        s = np.flatnonzero(np.abs(sim - t) <= 1.0)
        pos[s, 0] = low0
    truth = _truth(sim, pos)
    visits = visit_times(truth, plan, radius_m=5.0)
    assert [round(t) for t, _ in visits[(0, 0)]] == [10, 110, 310]
    r = revisit_gaps(visits, truth, drones=1, round_s=150.0, staggered_s=80.0, radius_m=5.0)
    assert r.per_vertex[(0, 0)]["worst_gap_s"] == 200.0 and r.worst_s == 200.0
    assert (0, 1) in r.never_visited and len(r.never_visited) == cell.n - 1
    r4 = revisit_gaps(visits, truth, drones=4, round_s=150.0, staggered_s=80.0, radius_m=5.0)
    assert r.worst_full_fleet_s == 200.0  # one airframe is the whole fleet of one
    assert r4.worst_full_fleet_s is None  # ... never the whole fleet of four: not measured
    assert r4.as_dict()["worst_full_fleet_over_round"] is None
    missed = coverage_after(visits, at_s=100.0, window_s=50.0)
    assert (0, 0) not in missed and (0, 1) in missed
    assert (0, 0) in coverage_after(visits, at_s=120.0, window_s=150.0)


def test_steady_gaps_count_the_rotation_and_the_round_as_flown() -> None:
    """Two airframes share a vertex, each passing it every 660 s in wind against a 600 s plan;
    airframe 2 is away for one of its rounds (a swap), so the vertex waits one flown round:
    1.1 plan rounds, 1.0 flown. The span's edges count as visits, and a round with no visit
    is counted."""
    sim = np.arange(0.0, 6401.0, 10.0)
    truth = _truth(sim, np.zeros((sim.size, 2, 3)))
    one = [(100.0 + 660.0 * i, 1) for i in range(8)]  # 100 ... 4720
    two = [(430.0 + 660.0 * i, 2) for i in range(8) if i != 3]  # misses its pass at 2410
    visits = {(0, 0): sorted(one + two)}
    st_ = steady_gaps(visits, truth, drones=2, from_s=0.0, until_s=4800.0, round_s=600.0)
    assert st_.worst_s == pytest.approx(660.0) and st_.worst_vertex == "0:0"
    assert st_.flown_round_s == pytest.approx(660.0)
    d = st_.as_dict()
    assert d["worst_over_round"] == 1.1 and d["worst_over_flown_round"] == 1.0
    assert st_.rounds_unvisited == 0
    # nobody after 5050 to the end at 6400: the round from 5400 is without a visit
    late = steady_gaps(visits, truth, drones=2, from_s=0.0, until_s=6400.0, round_s=600.0)
    assert late.worst_s == pytest.approx(1350.0) and late.rounds_unvisited == 1
    # one airframe alone, every round flown: no round flown without a visit (on the plan's
    # shorter round, one in eleven had none)
    alone = {(0, 0): [(5.0 + 660.0 * i, 1) for i in range(20)]}
    st1 = steady_gaps(alone, truth, drones=1, from_s=0.0, until_s=13200.0, round_s=600.0)
    assert st1.flown_round_s == pytest.approx(660.0) and st1.rounds_unvisited == 0
    assert st1.worst_s == pytest.approx(660.0)


def test_coverage_after_a_loss_tells_a_failure_from_both_drones_down() -> None:
    from ocu.soak.revisit import bound_airframe, coverage_after_loss

    plan = build_plan(load_mission(EXAMPLE))  # k = 4: vertex 0 is passed by drones 0 and 3
    sim = np.arange(0.0, 600.0, 1.0)
    pos = np.zeros((sim.size, 5, 3))
    up = np.ones((sim.size, 5), bool)
    up[:, 0] = sim < 100.0  # airframe 1 (drone 0) lost at t = 100
    truth = _truth(sim, pos, up)
    visits = {(0, j): [(50.0, 1)] for j in range(plan.cells[0].n)}  # nobody visits after t=100
    loss = {"sim_s": 100.0, "drone": 0, "sysid": 1}
    r = coverage_after_loss(plan, 150.0, [], truth, visits, loss)
    # every vertex has one drone flying throughout (airframes 2-4 never land): all failures
    assert len(r["missed_while_a_visitor_flew"]) == plan.cells[0].n and r["judged"]
    assert r["window_s"] == 187.5
    # airframe 4 (drone 3) recharging through the window: vertex 0 lost both its drones
    up[100:300, 3] = False
    r = coverage_after_loss(plan, 150.0, [], _truth(sim, pos, up), visits, loss)
    assert "0:0" in r["missed_with_both_visitors_down"]
    assert "0:0" not in r["missed_while_a_visitor_flew"]
    # a spare bound to drone 0 at t = 120 (airframe 5) flies: drone 0 covers vertex 0 again
    spare = [{"sim_s": 120.0, "drone": 0, "sysid": 5}]
    assert bound_airframe(spare, 0, 110.0) == 1 and bound_airframe(spare, 0, 130.0) == 5
    r = coverage_after_loss(plan, 150.0, spare, _truth(sim, pos, up), visits, loss)
    assert "0:0" in r["missed_while_a_visitor_flew"]


def test_a_recording_of_two_runs_is_refused(tmp_path: Path) -> None:
    from ocu.errors import OcuError

    plan = build_plan(load_mission(EXAMPLE))
    row = [[5000.0, t, 1, plan.frame.lat0, plan.frame.lon0, 0.0, 0.0, 1.0] for t in (0.2, 0.4)]
    one = np.array(row, dtype="<f8").tobytes()
    path = tmp_path / "truth.f8"
    path.write_bytes(one + one)
    with pytest.raises(OcuError, match="two runs in one"):
        load_truth(path, plan.frame)
    path.write_bytes(b"")
    with pytest.raises(OcuError, match="empty"):
        load_truth(path, plan.frame)


def _leg_truth(offsets: np.ndarray, plan_routes: Routes) -> tuple[Truth, Routes]:
    a, b = np.array(plan_routes.seq_points[1]), np.array(plan_routes.seq_points[4])
    sim = np.linspace(0.0, offsets.size * 0.1, offsets.size)
    along = a + np.linspace(0, 1, sim.size)[:, None] * (b - a)
    side = np.cross(b - a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    return _truth(sim, (along + offsets[:, None] * side)[:, None, :]), plan_routes


def test_the_corridor_criterion_fails_time_outside_and_excursions_beyond_the_gps_error() -> None:
    """The soak's verdict: at most 0.1 % of the tracked time outside the corridor, and no
    excursion beyond it by more than 3 x the GPS error (1-sigma) the airframe was given."""
    routes = Routes.of(build_plan(load_mission(EXAMPLE)))
    legs = {1: [LegRecord(-1e9, 1, 4, 3)]}
    inside = np.full(20_001, 1.5)
    t, r = _leg_truth(inside, routes)
    assert cross_track(t, r, legs, corridor_m=2.0).inside()
    # one sample in two thousand at 2.5 m: the time outside alone is within 0.1 %, but 0.5 m
    # beyond the corridor is more than a GPS error of 0.1 m excuses (0.3 m)...
    spike = inside.copy()
    spike[::2000] = 2.5
    t, r = _leg_truth(spike, routes)
    c = cross_track(t, r, legs, corridor_m=2.0, gps_sigma_m={1: 0.1})
    assert c.fraction_outside <= 0.001 and c.excursions() == {1: 0.2}
    assert not c.inside()
    # ... and within what 0.2 m does (0.6 m)
    assert cross_track(t, r, legs, corridor_m=2.0, gps_sigma_m={1: 0.2}).inside()
    # 0.2 % of the time outside, however little: fails
    often = inside.copy()
    often[::500] = 2.05
    t, r = _leg_truth(often, routes)
    c = cross_track(t, r, legs, corridor_m=2.0, gps_sigma_m={1: 0.5})
    assert c.fraction_outside > 0.001 and not c.excursions() and not c.inside()
    d = c.as_dict()
    assert d["p999_cross_track_m"] >= d["p99_cross_track_m"] and d["max_fraction_outside"] == 0.001
