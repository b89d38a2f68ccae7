"""Landing in place (ocu.safety.descent): the distance from a vertical descent to a segment,
against brute force; and on real plans, the descent is never farther from the other legs than
the certificate's own closest pair (a descent starts on a leg), and vertices, where two
drones' waypoints stand one above the other, are never clear."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocu.config import load_mission
from ocu.planning.plan import build_plan
from ocu.safety.descent import descent_clearance, descent_distance
from ocu.summary import PlannedMission

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
XY = st.floats(-200.0, 200.0)
Z = st.floats(0.0, 150.0)
POINT = st.tuples(XY, XY, Z)


@settings(max_examples=300, deadline=None)
@given(POINT, POINT, POINT)
def test_descent_distance_is_the_brute_force_minimum(
    q: tuple[float, float, float], a: tuple[float, float, float], b: tuple[float, float, float]
) -> None:
    qa, aa, ba = (np.array([p]) for p in (q, a, b))
    got = float(descent_distance(qa, aa, ba)[0])
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    s = aa + t * (ba - aa)  # points of the segment
    z = np.clip(s[:, 2], 0.0, q[2])  # the closest height on the descent to each
    on_descent = np.column_stack([np.full_like(z, q[0]), np.full_like(z, q[1]), z])
    brute = float(np.min(np.linalg.norm(s - on_descent, axis=1)))
    step = float(np.linalg.norm(ba - aa)) / 2000
    assert brute - step <= got <= brute + 1e-6


def test_on_the_example_plan_the_descent_is_measured_not_assumed() -> None:
    plan = build_plan(load_mission(EXAMPLE))
    report = descent_clearance(plan)
    cert = PlannedMission.of(plan).report
    assert report.min_m <= cert.min_m + report.step_m  # a descent starts on a leg
    assert 0.5 < report.clear_share < 1.0 and not report.safe
    # a vertex holds one drone's high waypoint above another's low one: never clear there
    assert report.min_m < 1e-6
    words = report.words(plan.legs)
    assert f"{100 * report.clear_share:.0f} % of the route" in words


def test_a_lower_requirement_clears_more_of_the_route() -> None:
    base = load_mission(EXAMPLE)
    tight = descent_clearance(build_plan(base.model_copy(update={"separation_m": 20.0})))
    loose = descent_clearance(build_plan(base))
    assert tight.requirement_m > loose.requirement_m
    assert tight.clear_share <= loose.clear_share
