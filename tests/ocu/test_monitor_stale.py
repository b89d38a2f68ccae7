"""The live monitor with positions of different ages: a separation check widens by the distance
the drone heard longer ago could have flown since, so no alarm is missed between two samples."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import PositionHeard
from ocu.fleet.airframe import Airframe
from ocu.planning.plan import Plan, build_plan
from ocu.safety.monitor import MAX_STALE_S, Monitor
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.safety import SafetyWatch
from ocu.store import Database
from tests.ocu.conftest import _config

PLAN: Plan = build_plan(_config(separation_m=5.0, corridor_m=2.0))
Vec = tuple[float, float, float]
CRUISE = PLAN.config.cruise_speed_mps
SEP = PLAN.config.separation_m


def _add(p: Vec, v: Vec, t: float) -> Vec:
    return (p[0] + v[0] * t, p[1] + v[1] * t, p[2] + v[2] * t)


def _within(speed: float) -> st.SearchStrategy[Vec]:
    """A velocity no faster than ``speed`` (m/s), any direction."""
    unit = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3).filter(
        lambda u: math.hypot(*u) > 1e-3
    )
    return st.builds(
        lambda u, f: tuple(c / math.hypot(*u) * f * speed for c in u),
        unit,
        st.floats(0.0, 1.0, allow_nan=False),
    )


offset = st.tuples(*[st.floats(-1.5 * SEP, 1.5 * SEP, allow_nan=False)] * 3)
place = st.tuples(
    st.floats(-50.0, 50.0, allow_nan=False),
    st.floats(-50.0, 50.0, allow_nan=False),
    st.floats(20.0, 60.0, allow_nan=False),
)


@settings(max_examples=400, deadline=None)
@given(
    place,
    offset,
    _within(CRUISE),
    _within(CRUISE),
    st.floats(0.0, MAX_STALE_S, allow_nan=False),
    st.sampled_from([1.0, 10.0, 4.5]),
)
def test_no_missed_alarm_when_the_older_position_has_moved_since(
    a: Vec, off: Vec, va: Vec, vb: Vec, age: float, scale: float
) -> None:
    """B is heard ``age`` mission seconds before A; it flew on at its velocity meanwhile. Where
    A and B are truly closer than the separation at A's update, the alarm is raised, whatever
    B's stale position measured (the figures stay the measured distance)."""
    true_b = _add(a, off, 1.0)
    b = _add(true_b, vb, -age)  # where B was when last heard
    mon = Monitor(PLAN, time_scale=scale)
    t0 = 1000.0
    assert mon.update_enu(2, b, velocity=vb, now=t0) == []
    alarms = mon.update_enu(1, a, velocity=va, now=t0 + age / scale)
    measured = math.dist(a, b)
    if math.dist(a, true_b) < SEP:
        (al,) = alarms
        assert al.raised and al.pair == (1, 2) and al.value_m < SEP
        assert al.measured_m == pytest.approx(measured, abs=1e-9)
        assert al.stale_s == pytest.approx(age, abs=1e-9)
        assert al.value_m <= math.dist(a, true_b) + 1e-9  # a bound: never above the truth
    for al in alarms:
        assert al.value_m == pytest.approx(max(0.0, measured - mon.plan_speed_mps * age))
    if measured <= mon.reach_m:
        assert mon.pairs()[(1, 2)] == pytest.approx(measured, abs=1e-12)
    else:
        assert (1, 2) not in mon.pairs()


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.tuples(place, _within(3.0 * CRUISE)), min_size=2, max_size=12),
    st.lists(
        st.tuples(st.integers(0, 11), st.floats(0.0, 0.6, allow_nan=False)),
        min_size=1,
        max_size=60,
    ),
    st.sampled_from([1.0, 10.0]),
)
def test_a_swarm_heard_unevenly_misses_no_alarm(
    drones: list[tuple[Vec, Vec]], heard: list[tuple[int, float]], scale: float
) -> None:
    """Drones fly straight at up to 3x the cruise speed (some faster than the grid's search
    covers); one at a time reports where it is. After each report, every drone heard within
    ``max_stale_s`` that is truly closer than the separation to the reporting drone is in
    alarm with it: no pair escapes the grid, the fast drones' list or the hysteresis."""
    mon = Monitor(PLAN, time_scale=scale)
    last: dict[int, float] = {}
    alarmed: set[tuple[int, int]] = set()
    t = 0.0  # wall seconds
    for key, dt in heard:
        key %= len(drones)
        t += dt / scale  # (up to 0.6 mission s between reports)
        p0, v = drones[key]
        for al in mon.update_enu(key, _add(p0, v, t * scale), velocity=v, now=t):
            assert al.pair is not None
            (alarmed.add if al.raised else alarmed.discard)(al.pair)
        last[key] = t
        here = _add(p0, v, t * scale)
        for other, when in last.items():
            if other == key or (t - when) * scale > mon.max_stale_s:
                continue
            q0, w = drones[other]
            if math.dist(here, _add(q0, w, t * scale)) < SEP:
                assert (min(key, other), max(key, other)) in alarmed
    assert {tuple(a["pair"]) for a in mon.active_alarms()} == alarmed


def test_a_head_on_pass_sampled_at_2_hz_between_samples_raises_the_alarm() -> None:
    """Two drones fly head-on at the cruise speed, 4.6 m apart sideways (the separation is
    5 m), each reporting at 2 Hz, alternately. Each report is measured against the other's,
    a quarter second old: every measured distance is above the separation (the crossing falls
    between the samples), though the drones pass 4.6 m apart. The monitor raises the alarm;
    without the widening (``max_stale_s=0``) it does not."""
    side, cross_t = 4.6, 2.0

    def at(key: int, t: float) -> Vec:
        sign = 1.0 if key == 1 else -1.0
        return (sign * CRUISE * (t - cross_t), 0.0 if key == 1 else side, 30.0)

    vel = {1: (CRUISE, 0.0, 0.0), 2: (-CRUISE, 0.0, 0.0)}
    samples = [(0.25 * i, 1 if i % 2 == 0 else 2) for i in range(17)]  # 0 .. 4 s
    for widen in (True, False):
        mon = Monitor(PLAN) if widen else Monitor(PLAN, max_stale_s=0.0)
        raised, cleared, measured = [], [], []
        last: dict[int, Vec] = {}
        for t, key in samples:
            last[key] = at(key, t)
            for al in mon.update_enu(key, last[key], velocity=vel[key], now=t):
                (raised if al.raised else cleared).append(al)
            if len(last) == 2:
                measured.append(math.dist(last[1], last[2]))
        # the premise: the sampled distances never go below the separation, the path does
        assert min(measured) > SEP
        dense = np.linspace(0.0, 4.0, 4001)
        assert min(math.dist(at(1, t), at(2, t)) for t in dense) == pytest.approx(side)
        assert mon.all_time is not None and mon.all_time[0] > SEP  # the figures: measured
        if not widen:
            assert raised == [] and cleared == []
            continue
        (up,) = raised
        assert up.pair == (1, 2) and up.value_m < SEP < (up.measured_m or 0.0)
        assert up.stale_s == pytest.approx(0.25) and up.at < cross_t + 0.25
        (down,) = cleared  # once they part: one clear, no chatter on the way
        assert down.at > cross_t and (down.measured_m or 0.0) > mon.sep_clear_m


def test_summary_reports_how_old_each_position_is() -> None:
    mon = Monitor(PLAN, time_scale=10.0)
    s = mon.summary()
    assert s["position_age_s"] == {} and s["max_position_age_s"] is None
    mon.update_enu(3, (0.0, 0.0, 30.0), now=100.0)
    mon.update_enu(7, (50.0, 0.0, 30.0), now=100.25)
    mon.update_enu(5, (90.0, 0.0, 30.0), now=100.3)
    s = mon.summary()
    assert s["position_age_s"] == {
        "3": pytest.approx(3.0),  # 0.3 wall s at x10
        "5": 0.0,
        "7": pytest.approx(0.5),
    }
    assert s["max_position_age_s"] == pytest.approx(3.0)
    assert list(s["position_age_s"]) == ["3", "5", "7"]
    mon.update_enu(3, (0.0, 0.0, 30.0), now=100.4)
    mon.remove(5)
    s = mon.summary()
    assert s["position_age_s"] == {"3": 0.0, "7": pytest.approx(1.5)}
    assert s["max_position_age_s"] == pytest.approx(1.5)
    # (the other figures are still there)
    for key in ("current_min", "all_time_min", "closest_pairs", "cross_track_m", "alarms"):
        assert key in s


def test_the_widening_is_capped_and_the_search_reaches_it() -> None:
    """A position older than ``max_stale_s`` is widened by that age only (documented bound);
    a neighbour beyond the figures' reach but within the capped widening is still found."""
    mon = Monitor(PLAN)
    far = mon.plan_speed_mps * mon.max_stale_s  # the most a cruising drone is widened by
    assert mon.cell_m >= SEP + far and mon.cell_m > mon.reach_m
    mon.update_enu(2, (0.0, 0.0, 30.0), now=0.0)
    d_in = SEP + far - 0.1
    assert d_in > mon.reach_m
    (al,) = mon.update_enu(1, (d_in, 0.0, 30.0), now=10.0)  # 2 heard 10 s ago
    assert al.raised and al.value_m == pytest.approx(SEP - 0.1)
    assert al.stale_s == pytest.approx(10.0) and al.measured_m == pytest.approx(d_in)
    assert mon.pairs() == {}  # beyond the figures' reach: no figure, but the alarm
    (a,) = mon.active_alarms()
    assert a["measured_m"] == pytest.approx(d_in) and a["distance_m"] == pytest.approx(d_in)
    assert a["checked_m"] == pytest.approx(SEP - 0.1) and a["stale_s"] == pytest.approx(10.0)
    mon.remove(1)
    assert mon.update_enu(1, (SEP + far + 0.1, 0.0, 30.0), now=10.0) == []  # beyond the cap


def test_a_drone_reported_faster_than_the_grid_covers_is_still_checked() -> None:
    mon = Monitor(PLAN)
    fast = 3.0 * mon.plan_speed_mps
    assert fast > mon.grid_speed_mps
    mon.update_enu(2, (0.0, 0.0, 30.0), velocity=(0.0, fast, 0.0), now=0.0)
    d = 2.0 * mon.cell_m  # outside every cell the grid search looks at
    (al,) = mon.update_enu(1, (d, 0.0, 30.0), now=mon.max_stale_s)
    assert al.raised and al.value_m == pytest.approx(max(0.0, d - fast * mon.max_stale_s))
    # its next report, at the plan's speed: a drone that far is no longer a concern
    mon.update_enu(2, (0.0, 0.0, 30.0), velocity=(0.0, 1.0, 0.0), now=mon.max_stale_s)
    (c,) = [a for a in mon.update_enu(1, (d, 0.0, 30.0), now=mon.max_stale_s) if not a.raised]
    assert c.pair == (1, 2) and c.measured_m == pytest.approx(d)


def test_unevenly_heard_neighbours_do_not_chatter() -> None:
    """Two drones fly side by side 8 m apart at 2 Hz, heard 10 ms apart then not for half a
    second: each check of A sees B 10 ms old, each of B sees A 0.49 s old. The pair could be
    within the separation every half second, so its alarm is raised once and stays; it clears
    once, when they part."""
    mon = Monitor(PLAN)
    v = (8.0, 0.0, 0.0)
    events = []
    for i in range(40):
        t = 0.5 * i
        gap = 8.0 if i < 30 else 8.0 + (i - 29) * 2.0
        events += mon.update_enu(1, (8.0 * t, 0.0, 30.0), velocity=v, now=t)
        events += mon.update_enu(2, (8.0 * t, gap, 30.0), velocity=v, now=t + 0.01)
    assert [a.raised for a in events] == [True, False]
    # cleared once the pair stays clear allowing for A's half-second-old position too
    assert (events[1].measured_m or 0.0) > mon.sep_clear_m + mon.plan_speed_mps * 0.49


def test_time_scale_and_reported_velocity_set_the_widening() -> None:
    mon = Monitor(PLAN, time_scale=10.0)
    mon.update_enu(2, (0.0, 0.0, 30.0), velocity=(20.0, 0.0, 0.0), now=5.0)
    (al,) = mon.update_enu(1, (14.0, 0.0, 30.0), now=5.05)  # 0.05 wall s: 0.5 mission s
    assert al.stale_s == pytest.approx(0.5)
    assert al.value_m == pytest.approx(14.0 - 20.0 * 0.5)
    mon = Monitor(PLAN, time_scale=10.0)  # slower than the plan: the plan's speed bounds it
    mon.update_enu(2, (0.0, 0.0, 30.0), velocity=(1.0, 0.0, 0.0), now=5.0)
    (al,) = mon.update_enu(1, (7.0, 0.0, 30.0), now=5.05)
    assert al.value_m == pytest.approx(7.0 - mon.plan_speed_mps * 0.5)
    # the plan's speed: its fastest flight, cruising while climbing
    cfg = PLAN.config
    assert mon.plan_speed_mps == pytest.approx(
        math.hypot(cfg.cruise_speed_mps, max(cfg.climb_speed_mps, cfg.descent_speed_mps))
    )
    with pytest.raises(ValueError):
        Monitor(PLAN, time_scale=0.0)


def test_an_alarm_raised_beyond_reach_ends_when_the_drone_lands_or_parts() -> None:
    for how in ("landed", "parted"):
        mon = Monitor(PLAN)
        mon.update_enu(2, (0.0, 0.0, 30.0), now=0.0)
        (up,) = mon.update_enu(1, (12.0, 0.0, 30.0), now=1.0)  # 12 m, 2 heard 1 s ago
        assert up.raised and up.measured_m == pytest.approx(12.0) and mon.reach_m < 12.0
        if how == "landed":
            (end,) = mon.remove(2, now=1.5, why="it landed")
            assert not end.raised and end.ended == "it landed"
            assert end.measured_m == pytest.approx(12.0)
        else:  # 1 jumps far beyond any cell the grid search looks at
            mon.update_enu(2, (0.0, 0.0, 30.0), now=1.0)
            (end,) = mon.update_enu(1, (900.0, 0.0, 30.0), now=1.0)
            assert not end.raised and end.ended is None
        assert mon.active_alarms() == [] and mon._alarmed == {}


def test_a_replan_with_other_speeds_resizes_the_grid() -> None:
    mon = Monitor(PLAN)
    mon.update_enu(1, (0.0, 0.0, 30.0), now=0.0)
    mon.update_enu(2, (20.0, 0.0, 30.0), velocity=(12.0, 0.0, 0.0), now=0.0)
    faster: Plan = build_plan(_config(separation_m=5.0, corridor_m=2.0, cruise_speed_mps=16.0))
    assert faster.frame == PLAN.frame
    mon.replan(faster)
    assert mon.plan_speed_mps > 16.0 and mon.cell_m > 5.0 + 16.0 * mon.max_stale_s
    (al,) = mon.update_enu(1, (0.0, 0.0, 30.0), now=1.0)
    assert al.value_m == pytest.approx(20.0 - mon.plan_speed_mps * 1.0)


def _airframe(sysid: int, lat: float, lon: float, v: Vec) -> Airframe:
    af = Airframe(sysid, first_seen=0.0, armed=True, lat=lat, lon=lon, alt_rel_m=30.0)
    af.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
    af.velocity_mps = v
    return af


def test_the_safety_watch_widens_by_the_reported_velocity_and_says_so(tmp_path: Path) -> None:
    db = Database(tmp_path / "ocu.sqlite")
    try:
        events = EventLog(db)
        binds = Bindings(db, drones=PLAN.drones, configured={})  # drone g: airframe g + 1
        watch = SafetyWatch(PLAN, events, binds, time_scale=10.0)
        assert watch.monitor.time_scale == 10.0

        def latlon(east: float) -> tuple[float, float]:
            ll = PLAN.frame.to_geodetic(np.array([east, 50.0, 0.0]))
            return float(ll[0]), float(ll[1])

        watch.on_position(PositionHeard(_airframe(1, *latlon(0.0), (12.0, 0.0, 0.0)), 100.0))
        watch.on_position(PositionHeard(_airframe(2, *latlon(6.0), (0.0, 0.0, 0.0)), 100.02))
        (ev,) = [e for e in events.recent() if e.kind == "separation"]
        assert ev.level == "alarm" and ev.data is not None
        # airframe 1 was 0.2 mission s old, reported at 12 m/s: 2.4 m less
        assert ev.data["value_m"] == pytest.approx(6.0 - 2.4, abs=0.01)
        assert ev.data["measured_m"] == pytest.approx(6.0, abs=0.01)
        assert ev.data["stale_s"] == pytest.approx(0.2, abs=1e-6)
        assert "3.60 m apart (6.00 m measured, positions 0.2 s old)" in ev.message
        s = watch.json()
        assert s["position_age_s"] == {"1": pytest.approx(0.2), "2": 0.0}
        (al,) = s["alarms"]
        assert al["sysids"] == [1, 2] and al["measured_m"] == pytest.approx(6.0, abs=0.01)
    finally:
        db.close()
