"""Vertex edits (Section VI): strict convexity; an incremental certificate equals a rebuild."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocu.safety.clearance import Clearance
from ocu.safety.convexity import convexity_problem
from ocu.safety.edit import check_move
from ocu.safety.nearset import PairClass
from tests.ocu.conftest import MakePlan

moves = st.lists(
    st.tuples(st.integers(0, 1000), st.floats(-40.0, 40.0), st.floats(-40.0, 40.0)),
    min_size=1,
    max_size=6,
)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    k=st.integers(3, 6),
    q=st.integers(2, 4),
    steps=moves,
    layout=st.sampled_from(["radial", "site"]),
)
def test_incremental_certificate_equals_a_rebuild(
    make_plan: MakePlan, k: int, q: int, steps: list[tuple[int, float, float]], layout: str
) -> None:
    plan = make_plan(
        k=k,
        n=q * k,
        low_m=20.0,
        high_m=120.0,
        ceiling_m=150.0,
        area__radius_m=300.0,
        pads__layout=layout,
    )
    cert = Clearance.build(plan)
    for raw_j, de, dn in steps:
        j = raw_j % plan.cells[0].n
        xy = cert.plan.cells[0].xy[j] + np.array([de, dn])
        lat, lon, _ = cert.plan.frame.to_geodetic(np.array([xy[0], xy[1], 0.0]))
        verdict = check_move(cert, cell=0, vertex=j, lat=float(lat), lon=float(lon))
        full = Clearance.build(verdict.plan)
        for pc in PairClass:
            assert verdict.clearance.class_min(pc) == pytest.approx(full.class_min(pc), abs=1e-9)
        rebuilt = full.report()
        assert verdict.report.ok == rebuilt.ok
        same = convexity_problem(verdict.plan.cells[0].xy) is None and rebuilt.ok
        assert verdict.accepted == same
        cert = verdict.clearance  # keep editing from the edited plan, accepted or not


def test_small_move_is_accepted_and_reports_new_clearance(make_plan: MakePlan) -> None:
    cert = Clearance.build(make_plan())
    lat, lon = cert.plan.vertex_latlon()[2]
    verdict = check_move(cert, cell=0, vertex=2, lat=float(lat) + 2e-5, lon=float(lon))
    assert verdict.accepted, verdict.reason
    assert verdict.reason.startswith("accepted: PASS")
    assert verdict.report.min_m != pytest.approx(cert.report().min_m)
    assert verdict.plan.edits == ((0, 2, float(lat) + 2e-5, float(lon)),)


def test_move_breaking_convexity_is_rejected(make_plan: MakePlan) -> None:
    cert = Clearance.build(make_plan())
    c = cert.plan.cells[0]
    inward = np.asarray(c.center) + 0.5 * (c.xy[3] - np.asarray(c.center))
    lat, lon, _ = cert.plan.frame.to_geodetic(np.array([inward[0], inward[1], 0.0]))
    verdict = check_move(cert, cell=0, vertex=3, lat=float(lat), lon=float(lon))
    assert not verdict.accepted
    assert "convex" in verdict.reason
    assert verdict.report.min_m > 0  # the clearance it would have had is still reported


def test_move_shrinking_clearance_below_requirement_is_rejected(make_plan: MakePlan) -> None:
    cert = Clearance.build(make_plan())
    c = cert.plan.cells[0]
    # slide vertex 1 along the circle towards vertex 2: convex, but a2 legs bunch up
    ang = np.arctan2(*(c.xy[1] - np.asarray(c.center))[::-1]) - 0.35
    xy = np.asarray(c.center) + c.radius * np.array([np.cos(ang), np.sin(ang)])
    lat, lon, _ = cert.plan.frame.to_geodetic(np.array([xy[0], xy[1], 0.0]))
    verdict = check_move(cert, cell=0, vertex=1, lat=float(lat), lon=float(lon))
    assert convexity_problem(verdict.plan.cells[0].xy) is None
    assert not verdict.accepted
    assert "FAIL" in verdict.reason
    assert verdict.report.min_m < verdict.report.requirement_m


def test_convexity_rules() -> None:
    square = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    assert convexity_problem(square) is None
    collinear = np.array([[0.0, 0], [1, 0], [2, 0], [2, 1], [0, 1]])
    assert "collinear" in (convexity_problem(collinear) or "")
    reflex = np.array([[0.0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]])
    assert "wrong way" in (convexity_problem(reflex) or "")
    theta = 2 * np.pi * 2 * np.arange(5) / 5  # pentagram: every turn left, winds twice
    star = np.column_stack([np.cos(theta), np.sin(theta)])
    assert "winds" in (convexity_problem(star) or "")
