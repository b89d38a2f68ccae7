"""Each drone's fence (ocu.safety.fence), on plans hypothesis draws: the drone's own legs and
pad are inside it by at least the margin asked for, a landing on its edge is measured against
every other drone's leg and holds the requirement in a one-cell plan, it has few points, and it
is never much wider than the cell grown by the margin."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from ocu.config import MissionConfig
from ocu.errors import PlanError
from ocu.planning.plan import Plan, build_plan
from ocu.preflight.fence import fence_items
from ocu.safety.fence import MAX_VERTICES, SIDES, ceiling_m, fence_for


def _plan(k: int, per: int, radius: float, pads: str, corridor: float, sep: float) -> Plan:
    return build_plan(MissionConfig.model_validate({
        "k": k, "n": k * per, "site": {"lat": 40.0, "lon": -74.0},
        "area": {"center": {"lat": 40.0 - radius / 111_320 * 1.6, "lon": -74.0},
                 "radius_m": radius},
        "low_m": 30.0, "high_m": 110.0, "corridor_m": corridor, "separation_m": sep,
        "pads": {"layout": pads},
    }))  # fmt: skip


plans = st.builds(
    _plan, st.integers(3, 8), st.integers(2, 4), st.floats(150.0, 600.0),
    st.sampled_from(["site", "radial"]), st.floats(0.5, 4.0), st.floats(2.0, 10.0),
)  # fmt: skip


@settings(max_examples=25, deadline=None)
@given(plans, st.data())
def test_a_drone_flies_inside_its_fence_by_the_margin(plan: Plan, data: st.DataObject) -> None:
    drone = data.draw(st.integers(0, plan.drones - 1))
    f = fence_for(plan, drone)
    poly = shapely.Polygon(f.ring)
    assert poly.is_valid and SIDES <= len(f.ring) <= MAX_VERTICES
    legs = plan.legs
    for i in np.flatnonzero(legs.owner == drone):
        track = shapely.LineString([legs.p0[i, :2], legs.p1[i, :2]])
        assert poly.contains(track)
        assert poly.exterior.distance(track) >= plan.requirement_m - 1e-6
    assert f.inner_m >= plan.requirement_m - 1e-6
    # every leg of the cell is inside too: landing on the edge keeps the requirement
    assert f.breach_m >= plan.requirement_m - 1e-6 and f.breach_safe(plan)
    assert f.breach_leg is not None and int(legs.owner[f.breach_leg]) != drone
    # never much wider than the cell's hull grown by the margin, and says by how much
    cell, _ = plan.cell_of(drone)
    pts = np.vstack([cell.xy, plan.pads[cell.first_drone : cell.first_drone + cell.k, :2]])
    grown = shapely.MultiPoint(pts).convex_hull.buffer(plan.requirement_m, quad_segs=64)
    assert grown.buffer(f.wide_m + 0.01).contains(poly)
    hull = shapely.MultiPoint(pts).convex_hull
    if len(hull.exterior.coords) - 1 <= MAX_VERTICES - SIDES:  # every side has its own line
        assert f.wide_m <= plan.requirement_m * (1 / math.cos(math.pi / SIDES) - 1) + 0.05
    assert f.ceiling_m == ceiling_m(plan.config) >= plan.config.high_m + plan.config.corridor_m


def test_the_fence_travels_as_arducopter_reads_it_back() -> None:
    plan = _plan(4, 2, 250.0, "site", 2.0, 5.0)
    f = fence_for(plan, 1)
    items = fence_items(f)
    n = len(f.ring)
    assert [i.seq for i in items] == list(range(n))
    assert {(i.command, i.frame, i.alt, i.param1) for i in items} == {(5001, 0, 0.0, n)}
    assert [(i.lat, i.lon) for i in items] == [tuple(p) for p in f.latlon.tolist()]


@settings(max_examples=20, deadline=None)
@given(st.floats(0.0, 2 * math.pi), st.floats(20.0, 300.0))
def test_an_airframe_launching_off_its_pad_stands_inside_its_fence(
    bearing: float, away: float
) -> None:
    """A spare carried out, or a drone that landed elsewhere: ArduCopter arms only inside its
    fence, so the fence holds where it stands (by the margin), and its legs as before."""
    plan = _plan(4, 2, 250.0, "site", 2.0, 5.0)
    pad = plan.pads[1, :2]
    start = pad + away * np.array([math.cos(bearing), math.sin(bearing)])
    f = fence_for(plan, 1, start=start)
    poly = shapely.Polygon(f.ring)
    assert poly.contains(shapely.Point(*start))
    assert poly.exterior.distance(shapely.Point(*start)) >= plan.requirement_m - 1e-6
    assert f.inner_m >= plan.requirement_m - 1e-6  # (its own legs and pad too)


def test_a_fence_inside_the_corridor_is_refused() -> None:
    plan = _plan(4, 2, 250.0, "site", 2.0, 5.0)
    with pytest.raises(PlanError, match="inside the corridor"):
        fence_for(plan, 0, margin_m=2.0)
