"""Launch schedule: staggering halves the revisit gap; conflicting launches never overlap."""

from __future__ import annotations

import numpy as np
import pytest

from ocu.planning.schedule import launch_schedule
from ocu.safety.clearance import Clearance
from tests.ocu.conftest import MakePlan


@pytest.mark.parametrize(("k", "n"), [(3, 6), (4, 8), (4, 16), (6, 12)])
def test_stagger_brings_each_vertex_near_half_a_round(make_plan: MakePlan, k: int, n: int) -> None:
    plan = make_plan(k=k, n=n)
    s = launch_schedule(plan)
    period = float(s.round_s.max())
    assert np.ptp(s.round_s) < 1e-9  # an evenly spaced plan: every drone's round is the same
    assert not s.drifting
    assert s.worst_revisit_s <= period / 2 + period / (2 * k) + 1e-6
    assert s.synchronized_revisit_s.max() > 0.75 * period  # launched together: ~ a whole round
    assert s.worst_revisit_s < s.synchronized_revisit_s.max()
    assert len(s.revisit_s) == n
    assert sorted(x.drone for x in s.slots) == list(range(k))
    assert [x.launch_s for x in s.slots] == sorted(x.launch_s for x in s.slots)


def test_round_time_follows_leg_lengths(make_plan: MakePlan) -> None:
    fast = {"cruise_speed_mps": 10.0, "climb_speed_mps": 20.0, "descent_speed_mps": 20.0}
    plan = make_plan(k=4, n=8, **fast)
    s = launch_schedule(plan)
    c = plan.cells[0]
    chord1 = float(np.linalg.norm(c.xy[1] - c.xy[0]))
    chord3 = float(np.linalg.norm(c.xy[3] - c.xy[0]))
    # with fast vertical rates a leg's speed is the horizontal one: (n/k)(l1 + l2) / v, plus
    # every leg's speeding up from rest and braking to rest (4 legs a round)
    cruising = (8 / 4) * (chord1 + chord3) / 10.0
    ramps = float(s.round_s[0]) - cruising
    assert 4 * 4.0 < ramps < 4 * 12.0
    # the ramps shrink with the acceleration and jerk limits, the cruising does not
    brisk = launch_schedule(make_plan(k=4, n=8, accel_mps2=5.0, jerk_mps3=20.0, **fast))
    assert cruising < float(brisk.round_s[0]) < cruising + 4 * 3.0
    gap = c.high - c.low
    assert s.round_m[0] == pytest.approx(2 * (np.hypot(chord1, gap) + np.hypot(chord3, gap)))


def test_conflicting_launches_are_kept_apart_in_time(make_plan: MakePlan) -> None:
    plan = make_plan(k=6, n=12, pads__layout="site", pads__spacing_m=2.0)
    cert = Clearance.build(plan)
    conflicts = cert.access_conflicts()
    assert conflicts  # pads 2 m apart: their launch legs conflict
    s = launch_schedule(plan, conflicts)
    win = {x.drone: (x.launch_s, x.launch_s + x.access_s) for x in s.slots}
    for a, b in conflicts:
        (a0, a1), (b0, b1) = win[a], win[b]
        assert a1 <= b0 or b1 <= a0, f"drones {a} and {b} would be on conflicting legs at once"
