"""The clearance certificate: exact figures, every build path agreeing, failures caught."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocu.planning.cell import Cell
from ocu.planning.plan import Plan
from ocu.safety.clearance import Clearance
from ocu.safety.convexity import convexity_problem
from ocu.safety.nearset import PairClass
from ocu.safety.search import all_pairs_near
from ocu.safety.symmetry import is_symmetric
from tests.ocu.conftest import MakePlan


def brute_force(plan: Plan, pc: PairClass) -> float:
    """Exhaustive exact minimum over every pair of the class (reference implementation)."""
    legs = plan.legs
    acc = legs.kind >= 2
    i, j = np.triu_indices(len(legs), k=1)
    other = legs.owner[i] != legs.owner[j]
    want = {
        PairClass.CIRCULATION: ~acc[i] & ~acc[j],
        PairClass.ACCESS: acc[i] ^ acc[j],
        PairClass.PADS: acc[i] & acc[j],
    }[pc]
    sel = other & want
    kernel = Clearance.build(plan).kernel
    d, _, _ = kernel.exact(i[sel], j[sel])
    return float(d.min()) if d.size else math.inf


def closed_form(*, k: int, n: int, radius: float, gap: float) -> float:
    """DESIGN.md: distance of two a2 legs from adjacent vertices crossing in plan view."""
    m = k - 1
    delta = gap * math.tan(math.pi / n) / math.tan(math.pi * m / n)
    w = 2 * radius * math.sin(math.pi / n) * math.cos(math.pi * m / n)
    return float((delta**-2 + w**-2) ** -0.5)


@pytest.mark.parametrize(
    ("k", "n", "radius", "low", "high"),
    [
        (3, 6, 200.0, 30.0, 100.0),
        (4, 8, 250.0, 30.0, 110.0),
        (5, 10, 400.0, 20.0, 120.0),
        (6, 12, 300.0, 25.0, 75.0),
    ],
)
def test_circulation_minimum_is_the_a2_crossing(
    make_plan: MakePlan, k: int, n: int, radius: float, low: float, high: float
) -> None:
    plan = make_plan(k=k, n=n, area__radius_m=radius, low_m=low, high_m=high)
    report = Clearance.build(plan).report()
    expect = closed_form(k=k, n=n, radius=radius, gap=high - low)
    assert report.circulation_min_m == pytest.approx(expect, rel=1e-6)
    assert report.circulation_min_m < (high - low) / (k - 1)
    assert report.closest is not None
    assert "a2" in report.closest.leg_a_text and "a2" in report.closest.leg_b_text


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    k=st.integers(3, 7),
    q=st.integers(2, 5),
    radius=st.floats(80.0, 900.0),
    gap=st.floats(5.0, 90.0),
    bearing=st.floats(0.0, 360.0),
    layout=st.sampled_from(["radial", "site"]),
)
def test_every_build_path_gives_the_exhaustive_minimum(
    make_plan: MakePlan, k: int, q: int, radius: float, gap: float, bearing: float, layout: str
) -> None:
    plan = make_plan(
        k=k,
        n=q * k,
        area__radius_m=radius,
        low_m=20.0,
        high_m=20.0 + gap,
        ceiling_m=200.0,
        bearing_deg=bearing,
        pads__layout=layout,
    )
    cert = Clearance.build(plan)
    assert cert.method == "symmetric"
    for pc in PairClass:
        assert cert.class_min(pc) == pytest.approx(brute_force(plan, pc), abs=1e-9)
    legs = plan.legs
    circ = legs.indices(legs.circulation)
    general = all_pairs_near(cert.kernel, circ, circ)
    assert float(general.d.min()) == pytest.approx(cert.class_min(PairClass.CIRCULATION), abs=1e-9)


def test_uneven_convex_polygon_with_intersecting_legs_fails(make_plan: MakePlan) -> None:
    """Vertices 0..3 form a parallelogram: a2 legs 0^2->2^1 and 1^2->3^1 bisect each other at
    the same altitude (H + L) / 2 — a real collision, in a strictly convex polygon."""
    plan = make_plan(k=3, n=6)
    xy = 20.0 * np.array([[0, 0], [10, 0], [14, 6], [4, 6], [-1, 5], [-2, 2]], dtype=float)
    assert convexity_problem(xy) is None  # strictly convex: rule 1 alone would accept it
    c = plan.cells[0]
    cell = Cell(
        index=0,
        k=3,
        n=6,
        first_drone=0,
        xy=xy,
        low=c.low,
        high=c.high,
        center=(float(xy[:, 0].mean()), float(xy[:, 1].mean())),
        radius=c.radius,
    )
    uneven = replace(plan, cells=(cell,))
    assert not is_symmetric(cell)
    report = Clearance.build(uneven).report()
    assert report.method == "all-pairs"
    assert report.circulation_min_m < 1e-9
    assert not report.ok and report.verdict().startswith("FAIL")
    assert report.closest is not None
    texts = {report.closest.leg_a_text, report.closest.leg_b_text}
    assert texts == {"a2 0^2->2^1 (drone 2)", "a2 1^2->3^1 (drone 0)"}
    mid = (c.low + c.high) / 2
    assert report.closest.point_a[2] == pytest.approx(mid)


def test_shared_landing_point_has_zero_clearance(make_plan: MakePlan) -> None:
    plan = make_plan(pads__layout="site", pads__spacing_m=1e-3)
    report = Clearance.build(plan).report()
    assert report.pads_min_m < 0.01
    assert report.pads_time_divided  # the site layout relies on the launch schedule


def test_radial_pads_keep_the_separation(make_plan: MakePlan) -> None:
    report = Clearance.build(make_plan()).report()
    assert report.ok
    assert report.access_min_m >= report.requirement_m
    assert report.pads_min_m >= report.requirement_m
    assert report.min_m == min(report.circulation_min_m, report.access_min_m, report.pads_min_m)


def test_requirement_is_separation_plus_two_corridors(make_plan: MakePlan) -> None:
    plan = make_plan(k=4, n=8, separation_m=7.0, corridor_m=3.25)
    report = Clearance.build(plan).report()
    assert report.requirement_m == 13.5
    assert report.circulation_min_m < 13.5 and not report.ok  # 13.49 m is just short
    assert "13.50 m (separation 7 m + 2 x corridor 3.25 m)" in report.verdict()
