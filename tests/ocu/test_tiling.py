"""Many cells (issue 15): the lattice keeps every cell inside the area and its neighbours'
pads apart; the certificate across cells equals the exhaustive one and its edit check a
rebuild, on any cell; what cannot be planned says why."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from ocu.errors import ConfigError, PlanError
from ocu.planning.plan import Plan, build_plan
from ocu.planning.tiling import advise_tiling, coverage_share
from ocu.safety.clearance import Clearance
from ocu.safety.edit import EditVerdict, check_move
from ocu.safety.nearset import PairClass
from tests.ocu.conftest import MakeConfig, MakePlan
from tests.ocu.test_clearance import brute_force

FIXTURE = HealthCheck.function_scoped_fixture
CELLS = {"low_m": 25.0, "high_m": 115.0, "separation_m": 6.0, "pads__offset_m": 10.0}


def _cells(make_plan: MakePlan, **extra: object) -> Plan:
    return make_plan(**{**CELLS, "area__radius_m": 600.0, **extra})


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    k=st.sampled_from([3, 4]), cells=st.integers(2, 9), q=st.integers(2, 3),
    radius=st.floats(40.0, 90.0), area=st.floats(500.0, 900.0),
)  # fmt: skip
def test_cells_stand_inside_the_area_apart_and_certify_as_all_pairs(
    make_plan: MakePlan, k: int, cells: int, q: int, radius: float, area: float
) -> None:
    plan = _cells(
        make_plan, k=k, n=q * k, cells__drones=cells * k, cells__radius_m=radius,
        area__radius_m=area,
    )  # fmt: skip
    assert len(plan.cells) == cells and plan.drones == cells * k
    assert plan.tiling is not None
    region = Polygon(plan.area.boundary).buffer(1e-6)
    for c in plan.cells:
        assert shapely.contains_xy(region, c.xy[:, 0], c.xy[:, 1]).all()  # every vertex inside
    centres = plan.tiling.centres
    gaps = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() >= plan.tiling.min_pitch_m - 1e-6  # pads apart by the requirement
    assert sorted({int(g) for c in plan.cells for g in range(c.first_drone, c.first_drone + k)}) \
        == list(range(plan.drones))  # fmt: skip
    cert = Clearance.build(plan)
    assert cert.method == "cells"
    for pc in PairClass:
        assert cert.class_min(pc) == pytest.approx(brute_force(plan, pc), abs=1e-9), pc


def test_cells_close_enough_to_pair_across_are_certified_across(make_plan: MakePlan) -> None:
    """With no separation to speak of the lattice packs cells so close that a1/a2 legs of
    neighbouring cells are among the closest pairs: the cross-cell search must find them."""
    plan = _packed(make_plan)
    cert = Clearance.build(plan)
    ns = cert.near[PairClass.CIRCULATION]
    across = plan.legs.cell[ns.i] != plan.legs.cell[ns.j]
    assert across.any()
    assert cert.class_min(PairClass.CIRCULATION) == pytest.approx(
        brute_force(plan, PairClass.CIRCULATION), abs=1e-9
    )


def _edit(cert: Clearance, raw_cell: int, raw_j: int, de: float, dn: float) -> EditVerdict:
    """Move vertex ``raw_j`` of cell ``raw_cell`` (both taken modulo what the plan has) by
    (de, dn) metres through the edit check."""
    plan = cert.plan
    cell = raw_cell % len(plan.cells)
    j = raw_j % plan.cells[cell].n
    xy = plan.cells[cell].xy[j] + np.array([de, dn])
    lat, lon, _ = plan.frame.to_geodetic(np.array([xy[0], xy[1], 0.0]))
    return check_move(cert, cell=cell, vertex=j, lat=float(lat), lon=float(lon))


def _packed(make_plan: MakePlan) -> Plan:
    """Cells packed so close (no separation to speak of) that legs pair across cells."""
    return _cells(
        make_plan, k=3, n=6, cells__drones=21, cells__radius_m=60.0, separation_m=0.5,
        corridor_m=0.0, pads__offset_m=0.5, area__radius_m=183.0,
    )  # fmt: skip


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    steps=st.lists(
        st.tuples(st.integers(0, 100), st.integers(0, 100), st.floats(-30, 30), st.floats(-30, 30)),
        min_size=1, max_size=4,
    ),
)  # fmt: skip
def test_an_edit_in_any_cell_checks_as_a_rebuild(
    make_plan: MakePlan, steps: list[tuple[int, int, float, float]]
) -> None:
    plan = _cells(make_plan, k=3, n=6, cells__drones=12, cells__radius_m=50.0)
    cert = Clearance.build(plan)
    for raw_cell, raw_j, de, dn in steps:
        verdict = _edit(cert, raw_cell, raw_j, de, dn)
        full = Clearance.build(verdict.plan)
        for pc in PairClass:
            assert verdict.clearance.class_min(pc) == pytest.approx(full.class_min(pc), abs=1e-9)
            assert full.class_min(pc) == pytest.approx(brute_force(verdict.plan, pc), abs=1e-9)
        cert = verdict.clearance


def test_an_area_too_small_says_how_many_cells_it_holds(make_plan: MakePlan) -> None:
    with pytest.raises(PlanError, match=r"the area holds \d+ cells of radius 80 m .* 250 are"):
        _cells(make_plan, k=4, n=8, cells__drones=1000, cells__radius_m=80.0)


def test_a_swarm_that_does_not_split_into_cells_is_refused_with_a_hint(
    make_config: MakeConfig,
) -> None:
    with pytest.raises(
        ConfigError, match=r"cells\.drones = 1002 .*\(try cells\.drones = 1000 or 1004\)"
    ):
        make_config(**CELLS, k=4, n=8, cells__drones=1002, cells__radius_m=80.0)
    with pytest.raises(ConfigError, match=r"pads\.layout = 'radial'"):
        make_config(**CELLS, k=4, n=8, cells__drones=8, cells__radius_m=80.0, pads__layout="site")


def test_the_advisor_chooses_the_most_drones_per_cell_that_fit(make_config: MakeConfig) -> None:
    base = make_config(**CELLS, area__radius_m=2000.0)
    advice = advise_tiling(base, 1000)
    assert advice.chosen is not None
    chosen = advice.chosen
    assert chosen.fits and chosen.clearance_m >= base.requirement_m
    assert all(s.k <= chosen.k or not s.fits for s in advice.shapes)
    # what it chose certifies as a whole plan
    cfg = make_config(
        **CELLS, area__radius_m=2000.0, k=chosen.k, n=chosen.n, cells__drones=1000,
        cells__radius_m=chosen.radius_m,
    )  # fmt: skip
    report = Clearance.build(build_plan(cfg)).report()
    assert report.ok, report.verdict()
    assert "cells of" in advice.words()


def test_coverage_is_the_share_of_the_area_near_a_vertex() -> None:
    square = np.array([[0, 0], [100, 0], [100, 100], [0, 100], [0, 0]], dtype=float)
    assert coverage_share(square, np.array([[50.0, 50.0]]), 80.0) == pytest.approx(1.0)
    quarter = coverage_share(square, np.array([[0.0, 0.0]]), 50.0)
    assert quarter == pytest.approx(math.pi * 50**2 / 4 / 100**2, rel=2e-3)  # 64-gon discs
    assert coverage_share(square, np.zeros((0, 2)), 50.0) == 0.0


def _square(lat: float, lon: float, half_m: float) -> list[list[float]]:
    dlat = half_m / 111_195.0
    dlon = dlat / math.cos(math.radians(lat))
    return [
        [lon - dlon, lat - dlat], [lon + dlon, lat - dlat], [lon + dlon, lat + dlat],
        [lon - dlon, lat + dlat], [lon - dlon, lat - dlat],
    ]  # fmt: skip


@pytest.mark.parametrize("hole_m", [0.0, 300.0])
def test_a_hole_in_the_area_holds_no_cell_and_no_pad_and_is_not_area(hole_m: float) -> None:
    """A polygon's holes (a lake, a building, a no-fly zone) are left out: no vertex nor pad of
    any cell within them, and the coverage share is of the area around them."""
    from ocu.config import load_mission
    from ocu.summary import tiling_json
    from tests.ocu.conftest import BASE

    lat, lon = 40.012, -74.0
    rings = [_square(lat, lon, 900.0)] + ([_square(lat, lon, hole_m)] if hole_m else [])
    values = {k: v for k, v in BASE.items() if not k.startswith("area.")}
    values |= {f"cells.{k}": v for k, v in {"drones": 36, "radius_m": 60.0}.items()}
    values |= {"k": 3, "n": 6, "low_m": 25.0, "high_m": 115.0, "separation_m": 6.0}
    values |= {"pads.offset_m": 10.0, "pads.layout": "radial", "reach_m": 20_000.0}
    values["area.polygon_geojson"] = {"type": "Polygon", "coordinates": rings}
    plan = build_plan(load_mission(None, values))
    assert len(plan.cells) == 12 and len(plan.area.holes) == (1 if hole_m else 0)
    if hole_m:
        hole = Polygon(plan.area.holes[0])
        assert hole.area == pytest.approx((2 * hole_m) ** 2, rel=0.01)
        for c in plan.cells:
            assert not shapely.intersects_xy(hole, c.xy[:, 0], c.xy[:, 1]).any()
        pads = plan.pads[:, :2]
        assert not shapely.intersects_xy(hole, pads[:, 0], pads[:, 1]).any()
        legs = shapely.linestrings(np.stack([plan.legs.p0[:, :2], plan.legs.p1[:, :2]], axis=1))
        assert not shapely.intersects(hole, legs).any()  # circulation and access alike
    coverage = tiling_json(plan)["coverage"]
    share, reach = coverage["share"], coverage["distance_m"]
    vertices = shapely.points(np.vstack([c.xy for c in plan.cells]))
    near = shapely.union_all(shapely.buffer(vertices, reach, quad_segs=16))
    area = plan.area.polygon
    assert share == pytest.approx(area.intersection(near).area / area.area, abs=1e-9)


def _pairs(cert: Clearance, pc: PairClass) -> set[tuple[int, int]]:
    ns = cert.near[pc]
    return {(min(int(a), int(b)), max(int(a), int(b))) for a, b in zip(ns.i, ns.j, strict=True)}


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    steps=st.lists(
        st.tuples(st.integers(0, 100), st.integers(0, 100), st.floats(-15, 15), st.floats(-15, 15)),
        min_size=1, max_size=3,
    ),
)  # fmt: skip
def test_an_edit_among_packed_cells_finds_every_near_pair_a_rebuild_finds(
    make_plan: MakePlan, steps: list[tuple[int, int, float, float]]
) -> None:
    """Cells packed so close that legs of every kind pair across cells: the edit check looks at
    the near cells' legs only, and must still find every pair within each near set's limit."""
    plan = _packed(make_plan)
    cert = Clearance.build(plan)
    legs = plan.legs
    across = {
        pc: bool((legs.cell[cert.near[pc].i] != legs.cell[cert.near[pc].j]).any())
        for pc in PairClass
    }
    assert across[PairClass.CIRCULATION] and across[PairClass.ACCESS]  # the case is exercised
    for raw_cell, raw_j, de, dn in steps:
        verdict = _edit(cert, raw_cell, raw_j, de, dn)
        full = Clearance.build(verdict.plan)
        for pc in PairClass:
            limit = min(verdict.clearance.near[pc].limit, full.near[pc].limit)
            mine = {p for p in _pairs(verdict.clearance, pc)}
            theirs = _pairs(full, pc)
            d = {(min(int(a), int(b)), max(int(a), int(b))): float(x) for a, b, x in
                 zip(full.near[pc].i, full.near[pc].j, full.near[pc].d, strict=True)}  # fmt: skip
            assert {p for p in theirs if d[p] < limit - 1e-9} <= mine, pc  # (ties at the limit)
            assert verdict.clearance.class_min(pc) == pytest.approx(full.class_min(pc), abs=1e-9)
        cert = verdict.clearance
