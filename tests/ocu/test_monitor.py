"""The live monitor: spatial hash against brute force, cross-track, alarms with hysteresis."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocu.planning.geodesy import FloatArray
from ocu.planning.plan import Plan, build_plan
from ocu.planning.waypoint_table import waypoint_table
from ocu.safety.monitor import Monitor
from ocu.safety.projection import MAX_ERROR_M, Projection
from ocu.safety.route import segment_distance
from tests.ocu.conftest import MakePlan, _config

PLAN: Plan = build_plan(_config(separation_m=5.0, corridor_m=2.0))

coord = st.floats(-60.0, 60.0, allow_nan=False)
point = st.tuples(coord, coord, st.floats(0.0, 40.0, allow_nan=False))


def _v(a: FloatArray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _brute(pos: dict[int, tuple[float, float, float]], below: float) -> set[tuple[int, int]]:
    return {
        (a, b)
        for a, b in itertools.combinations(sorted(pos), 2)
        if math.dist(pos[a], pos[b]) < below
    }


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 30), point), min_size=1, max_size=120))
def test_spatial_hash_alarms_exactly_the_pairs_brute_force_finds(
    moves: list[tuple[int, tuple[float, float, float]]],
) -> None:
    """After any sequence of moves, the pairs in alarm are those closer than the separation
    (or, by hysteresis, still within the clear distance having been closer), and every pair
    within reach is known with its exact distance."""
    mon = Monitor(PLAN)
    pos: dict[int, tuple[float, float, float]] = {}
    alarmed: set[tuple[int, int]] = set()
    for key, p in moves:
        pos[key] = p
        for al in mon.update_enu(key, p):
            assert al.pair is not None
            (alarmed.add if al.raised else alarmed.discard)(al.pair)
        # the model: a pair enters below separation, leaves above the clear distance
        for pair in itertools.combinations(sorted(pos), 2):
            d = math.dist(pos[pair[0]], pos[pair[1]])
            if key in pair and d < mon.separation_m:
                assert pair in alarmed
            if key in pair and d > mon.sep_clear_m:
                assert pair not in alarmed
    below = _brute(pos, mon.separation_m)
    assert below <= alarmed
    assert alarmed <= _brute(pos, mon.sep_clear_m + 1e-9)
    within = {
        p
        for p in itertools.combinations(sorted(pos), 2)
        if math.dist(*(pos[k] for k in p)) <= mon.reach_m
    }
    assert set(mon.pairs()) == within
    for (a, b), d in mon.pairs().items():
        assert math.isclose(d, math.dist(pos[a], pos[b]), abs_tol=1e-9)
    cur = mon.current_min()
    close = [math.dist(pos[a], pos[b]) for a, b in itertools.combinations(sorted(pos), 2)]
    close = [d for d in close if d <= mon.reach_m]
    assert (cur is None) == (not close)
    if cur is not None:
        assert math.isclose(cur[0], min(close), abs_tol=1e-9)


def test_all_time_and_per_pair_minimum() -> None:
    # (drone 1's position ages as drone 2 moves: its alarms widen by that, but the figures
    # here are the measured distances, as the operator reads them, and stay so)
    mon = Monitor(PLAN)
    mon.update_enu(1, (0.0, 0.0, 30.0), now=1.0)
    mon.update_enu(2, (6.0, 0.0, 30.0), now=1.0)
    mon.update_enu(2, (3.0, 0.0, 30.0), now=2.0)
    mon.update_enu(2, (7.0, 0.0, 30.0), now=3.0)
    assert mon.pair_min(1, 2) == 3.0
    assert mon.current_min() == (7.0, (1, 2))
    assert mon.all_time == (3.0, (1, 2), 2.0)
    mon.update_enu(2, (500.0, 0.0, 30.0), now=4.0)  # far away: no current pair, history kept
    assert mon.current_min() is None
    assert mon.pair_min(2, 1) == 3.0
    s = mon.summary()
    assert s["current_min"] is None and s["all_time_min"]["distance_m"] == 3.0


def test_separation_alarm_fires_and_clears_with_hysteresis() -> None:
    mon = Monitor(PLAN)  # separation 5 m, clears above 5.5 m
    assert mon.update_enu(1, (0.0, 0.0, 30.0)) == []
    assert mon.update_enu(2, (5.2, 0.0, 30.0)) == []
    (a,) = mon.update_enu(2, (4.9, 0.0, 30.0), now=7.0)
    assert a.kind == "separation" and a.raised and a.pair == (1, 2)
    # drone 1 was last heard at 0, 7 s before: it could have flown onto drone 2 since, so the
    # distance checked is 0 (what a safety engineer wants: the alarm fires, as it did, and says
    # the worst case), and the 4.9 m measured and the position's age come with it
    assert a.value_m == 0.0 and a.at == 7.0
    assert math.isclose(a.measured_m or 0.0, 4.9) and a.stale_s == 7.0
    assert mon.update_enu(2, (5.3, 0.0, 30.0)) == []  # inside the hysteresis band: no chatter
    assert mon.update_enu(1, (-0.1, 0.0, 30.0)) == []
    assert [x["pair"] for x in mon.active_alarms()] == [[1, 2]]
    (c,) = mon.update_enu(2, (5.6, 0.0, 30.0))
    assert not c.raised and c.pair == (1, 2)
    assert mon.active_alarms() == []
    # parting by a jump far beyond the grid neighbourhood also clears
    mon.update_enu(2, (1.0, 0.0, 30.0))
    (c,) = mon.update_enu(2, (900.0, 0.0, 30.0))
    assert not c.raised
    # removal (landing) clears too
    mon.update_enu(2, (1.0, 0.0, 30.0))
    (c,) = mon.remove(2)
    assert not c.raised and mon.summary()["airborne"] == 1


def test_cross_track_is_the_distance_to_the_reported_leg() -> None:
    mon = Monitor(PLAN)
    table = waypoint_table(PLAN)
    c = PLAN.cells[0]
    a, b = c.low_point(0), c.high_point(1)  # drone 0's a1 leg 0^1 -> 1^2
    frm, to = table.low_seq(0), table.high_seq(1)
    mid = (a + b) / 2
    normal = np.cross(b - a, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    for off in (0.0, 1.0, 1.9):
        mon.update_enu(1, _v(mid + off * normal), leg_from=frm, leg_to=to)
        assert math.isclose(mon.cross_track()[1] or 0.0, off, abs_tol=1e-9)
    (al,) = mon.update_enu(1, _v(mid + 2.5 * normal), leg_from=frm, leg_to=to)
    assert al.kind == "corridor" and al.raised and al.key == 1
    assert mon.update_enu(1, _v(mid + 1.9 * normal), leg_from=frm, leg_to=to) == []
    for _ in range(mon.settle - 1):  # back inside, but not yet for long: still alarmed
        assert mon.update_enu(1, _v(mid + 1.7 * normal), leg_from=frm, leg_to=to) == []
    assert mon.update_enu(1, _v(mid + 2.2 * normal), leg_from=frm, leg_to=to) == []  # out again
    for _ in range(mon.settle - 1):
        assert mon.update_enu(1, _v(mid + 1.7 * normal), leg_from=frm, leg_to=to) == []
    (al,) = mon.update_enu(1, _v(mid + 1.7 * normal), leg_from=frm, leg_to=to)
    assert not al.raised
    # no leg reported: no figure, no alarm
    mon.update_enu(1, (0.0, 0.0, 30.0))
    assert mon.cross_track()[1] is None


def test_access_legs_follow_the_flown_path() -> None:
    """Launch pad -> i^1 is flown up above the pad, then level at L: on that path, no error."""
    mon = Monitor(PLAN)
    table = waypoint_table(PLAN)
    pad = PLAN.pads[0]
    low = PLAN.cells[0].low
    pad_seq, first = table.pad_seq(0), table.low_seq(0)
    for z in (pad[2] + 1.0, low / 2, low):  # climbing above the pad (takeoff, then launch)
        p = (float(pad[0]), float(pad[1]), float(z))
        mon.update_enu(1, p, leg_from=pad_seq, leg_to=pad_seq, leg_rule=0)
        assert math.isclose(mon.cross_track()[1] or 0.0, 0.0, abs_tol=1e-9)
        mon.update_enu(1, p, leg_from=pad_seq, leg_to=first, leg_rule=1)
        assert math.isclose(mon.cross_track()[1] or 0.0, 0.0, abs_tol=1e-9)
    end = PLAN.cells[0].low_point(0)
    half = (float((pad[0] + end[0]) / 2), float((pad[1] + end[1]) / 2), float(low) + 1.5)
    mon.update_enu(1, half, leg_from=first, leg_to=pad_seq, leg_rule=5)  # return at L
    assert math.isclose(mon.cross_track()[1] or 0.0, 1.5, abs_tol=1e-9)
    mon.update_enu(1, half, leg_from=first, leg_to=pad_seq, leg_rule=0)  # emergency: no path
    assert mon.cross_track()[1] is None


@settings(max_examples=100, deadline=None)
@given(st.tuples(coord, coord), st.floats(0.0, 1.0), st.floats(0.0, 5.0))
def test_a_launch_off_the_pad_is_judged_from_where_it_took_off(
    origin: tuple[float, float], t: float, off: float
) -> None:
    """A spare launched where it stands flies up there, then level to i^1: its takeoff and
    launch legs are judged on that path, until its next launch says otherwise."""
    mon = Monitor(PLAN)
    table = waypoint_table(PLAN)
    low = float(PLAN.cells[0].low)
    pad_seq, first = table.pad_seq(0), table.low_seq(0)
    end = PLAN.cells[0].low_point(0)
    mon.launched_from(1, origin)
    up = (origin[0], origin[1], low * t)
    mon.update_enu(1, up, leg_from=pad_seq, leg_to=pad_seq, leg_rule=0)  # takeoff
    assert math.isclose(mon.cross_track()[1] or 0.0, 0.0, abs_tol=1e-9)
    # level at L toward i^1, ``off`` metres above the line
    at = (origin[0] + t * (end[0] - origin[0]), origin[1] + t * (end[1] - origin[1]), low + off)
    mon.update_enu(1, at, leg_from=pad_seq, leg_to=first, leg_rule=1)
    assert math.isclose(mon.cross_track()[1] or 0.0, abs(off), abs_tol=1e-6)
    # the next launch is from its pad: judged on the pad's access legs again
    mon.launched_from(1, None)
    mon.update_enu(1, at, leg_from=pad_seq, leg_to=first, leg_rule=1)
    pad = PLAN.pads[0]
    planned = segment_distance(at, (float(pad[0]), float(pad[1]), low), _v(end))
    assert math.isclose(mon.cross_track()[1] or 0.0, planned, abs_tol=1e-6)


@settings(max_examples=200, deadline=None)
@given(point, point, point)
def test_segment_distance_matches_dense_sampling(
    p: tuple[float, float, float], a: tuple[float, float, float], b: tuple[float, float, float]
) -> None:
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    samples = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    sampled = float(np.min(np.linalg.norm(samples - np.asarray(p), axis=1)))
    d = segment_distance(p, a, b)
    assert d <= sampled + 1e-9
    assert sampled - d <= float(np.linalg.norm(np.subtract(b, a))) / 20000 + 1e-9


def test_fast_projection_is_within_a_centimetre_of_pymap3d(make_plan: MakePlan) -> None:
    for radius in (250.0, 5000.0):
        plan = make_plan(area__radius_m=radius, reach_m=12_000.0)
        proj = Monitor(plan).projection
        assert proj.fast and proj.max_error_m < MAX_ERROR_M
        rng = np.random.default_rng(7)
        enu = rng.uniform(-1.3 * radius, 1.3 * radius, size=(300, 3))
        enu[:, 1] += 400.0
        ll = plan.frame.to_geodetic(enu)
        for (lat, lon, alt), exact in zip(ll, enu, strict=True):
            got = proj.to_enu(float(lat), float(lon), float(alt))
            assert math.hypot(got[0] - exact[0], got[1] - exact[1]) < MAX_ERROR_M
            assert got[2] == alt
    # outside the fitted box it falls back to the exact map
    far = Projection.fit(PLAN.frame, np.zeros((1, 3)), margin_m=100.0)
    ll = PLAN.frame.to_geodetic(np.array([20_000.0, -15_000.0, 3.0]))
    got = far.to_enu(float(ll[0]), float(ll[1]), 3.0)
    assert math.hypot(got[0] - 20_000.0, got[1] + 15_000.0) < 1e-6


def test_edit_keeps_a_drone_on_its_old_leg_until_it_reports_a_new_one() -> None:
    from ocu.safety.clearance import Clearance
    from ocu.safety.edit import check_move

    mon = Monitor(PLAN)
    table = waypoint_table(PLAN)
    c = PLAN.cells[0]
    a, b = c.low_point(0), c.high_point(1)
    frm, to = table.low_seq(0), table.high_seq(1)
    mid = _v((a + b) / 2)
    mon.update_enu(1, mid, leg_from=frm, leg_to=to)
    ll = PLAN.vertex_latlon(0)[1]
    moved = check_move(
        Clearance.build(PLAN), cell=0, vertex=1, lat=float(ll[0]) + 2e-5, lon=float(ll[1])
    )
    assert moved.accepted
    mon.replan(moved.plan)
    mon.update_enu(1, mid, leg_from=frm, leg_to=to)
    assert math.isclose(mon.cross_track()[1] or 0.0, 0.0, abs_tol=1e-9)  # old table still
    nxt = table.low_seq(4 % c.n)
    mon.update_enu(1, mid, leg_from=to, leg_to=nxt)  # new leg: the new table
    new_b = moved.plan.cells[0].high_point(1)
    want = segment_distance(mid, _v(new_b), _v(c.low_point(4 % c.n)))
    assert math.isclose(mon.cross_track()[1] or 0.0, want, abs_tol=1e-9)


def test_a_corridor_alarm_that_ends_without_coming_back_says_why() -> None:
    """Landing (or an emergency leg with no planned path) ends a corridor alarm: it is not
    'back within', and the figure is the last one measured, not the worst."""
    table = waypoint_table(PLAN)
    c = PLAN.cells[0]
    a, b = c.low_point(0), c.high_point(1)
    frm, to = table.low_seq(0), table.high_seq(1)
    normal = np.cross(b - a, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    mid = (a + b) / 2
    for why_case in ("landed", "left"):
        mon = Monitor(PLAN)
        (up,) = mon.update_enu(1, _v(mid + 6.0 * normal), leg_from=frm, leg_to=to)
        assert up.raised and up.kind == "corridor"
        mon.update_enu(1, _v(mid + 3.0 * normal), leg_from=frm, leg_to=to)  # still outside
        if why_case == "landed":
            (end,) = mon.remove(1, why="it landed")
            assert end.ended == "it landed"
        else:  # land-now: the agent reports the way down as no planned leg (table seq 0)
            (end,) = mon.update_enu(1, _v(mid + 3.0 * normal), leg_from=frm, leg_to=0)
            assert end.ended is not None and "left its planned legs" in end.ended
            assert mon.update_enu(1, _v(mid + 9.0 * normal), leg_from=frm, leg_to=0) == []
        assert not end.raised and math.isclose(end.value_m, 3.0, abs_tol=1e-6)
        assert mon.active_alarms() == []


def test_each_drone_is_judged_on_the_table_it_reports_flying() -> None:
    """After an edit a drone may fly the old table a while (it adopts at a leg boundary, and
    later when it stands on the vertex that moved): its leg is read in the table whose CRC it
    reports, so flying the old leg raises nothing, and the same position on the new table's
    leg does."""
    table = waypoint_table(PLAN)
    c = PLAN.cells[0]
    lat, lon = PLAN.vertex_latlon(0)[1]
    edited = PLAN.with_vertex(0, 1, float(lat) + 9e-5, float(lon))  # vertex 1 moves 10 m north
    new_table = waypoint_table(edited)
    assert table.crc != new_table.crc
    mon = Monitor(PLAN)
    frm, to = table.low_seq(0), table.high_seq(1)  # drone 0's leg 0^1 -> 1^2 (1 moves)
    on_old = _v((c.low_point(0) + c.high_point(1)) / 2)
    assert mon.update_enu(1, on_old, leg_from=frm, leg_to=to, table_crc=table.crc) == []
    mon.remove(1)
    mon.replan(edited)
    assert mon.update_enu(2, on_old, leg_from=frm, leg_to=to, table_crc=table.crc) == []
    assert (mon.cross_track()[2] or 0.0) < 1e-6  # on the old leg, exactly
    mon.remove(2)
    (alarm,) = mon.update_enu(3, on_old, leg_from=frm, leg_to=to, table_crc=new_table.crc)
    assert alarm.kind == "corridor" and alarm.raised and alarm.value_m > 3.0
