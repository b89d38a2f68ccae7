"""Many cells over one area: a hexagonal lattice of circulant cells (issue 15).

One circulant cell clears its legs by less than (H - L) / (k - 1) for any n and radius: 1000
drones in one cell clear each other by a tenth of a millimetre. A large swarm is planned as
many small independent cells instead: each of ``k`` drones on ``n`` vertices of a circle of
the same radius, its radial pads just outside its own vertices. The cells stand on a hexagonal
lattice (the densest packing of circles), every vertex inside the area.

A cell's *footprint* is its circle grown by its pads' offset: nothing of the cell — legs, pads,
launch and landing legs — lies outside it. Two neighbouring cells are therefore at least
``pitch - 2 x footprint`` apart in plan view, whatever their altitudes, and the lattice is
never denser than ``2 x footprint + requirement``. Within that bound the pitch is made as wide
as the area allows for the cells needed, so the swarm spreads over the whole area. The
certificate (:mod:`ocu.safety.clearance`) then measures every pair anyway, within and across
cells; the bound only makes the tiling certify by construction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from ocu.config import MissionConfig, PadConfig
from ocu.errors import PlanError
from ocu.planning.advisor import RADII_M, CellsAdvice, advise_cells
from ocu.planning.area import resolve_area
from ocu.planning.cell import Cell
from ocu.planning.geodesy import FloatArray, LocalFrame
from ocu.planning.vertex import place_on_circle

_SEARCH_STEPS = 40  #: bisection steps of the pitch (1e-12 of the area's width)


@dataclass(frozen=True, slots=True)
class Tiling:
    """Where the cells stand: their centres and the lattice's figures."""

    centres: FloatArray  #: (cells, 2) ENU metres, nearest the maintenance site first
    pitch_m: float  #: distance between neighbouring centres
    min_pitch_m: float  #: the densest lattice allowed (2 x footprint + requirement)
    capacity: int  #: cells the area holds at the densest lattice
    footprint_m: float  #: a cell's circle grown by its pads' offset

    @property
    def gap_m(self) -> float:
        """Plan-view gap between the footprints of neighbouring cells."""
        return self.pitch_m - 2.0 * self.footprint_m


def footprint_m(radius: float, pads: PadConfig) -> float:
    """How far from its centre anything of a cell lies (radial pads stand outside)."""
    return radius + pads.offset_m


def lattice(region: Polygon | MultiPolygon, pitch: float) -> FloatArray:
    """(m, 2) points of a hexagonal lattice of ``pitch`` inside ``region``, one point on its
    centroid (or, for a region that does not hold its centroid, a point inside it): a small
    region still gets its cell, and a round one its centred rings."""
    if region.is_empty:
        return np.zeros((0, 2))
    origin = region.centroid
    if not region.contains(origin):
        origin = region.representative_point()
    ox, oy = origin.coords[0]
    minx, miny, maxx, maxy = region.bounds
    dy = pitch * math.sqrt(3.0) / 2.0
    rows = np.arange(math.floor((miny - oy) / dy), math.ceil((maxy - oy) / dy) + 1)
    cols = np.arange(math.floor((minx - ox) / pitch) - 1, math.ceil((maxx - ox) / pitch) + 2)
    gx, gy = np.meshgrid(cols, rows)
    x = ox + pitch * (gx + 0.5 * (gy % 2))
    y = oy + dy * gy
    inside = shapely.contains_xy(region, x, y)
    return np.column_stack([x[inside], y[inside]])


def _region(
    boundary: FloatArray, radius: float, inset: float, holes: Sequence[FloatArray] = (),
    reach: float = 0.0,
) -> Polygon | MultiPolygon:  # fmt: skip
    """Where a cell's centre may stand: every vertex inside the area, less the inset, and the
    whole cell with its pads (``reach`` from its centre) clear of the area's holes."""
    region = Polygon(boundary).buffer(0).buffer(-(inset + radius))
    if holes:
        around = max(reach, radius) + inset
        region = region.difference(shapely.union_all([Polygon(h).buffer(around) for h in holes]))
    assert isinstance(region, Polygon | MultiPolygon)
    return region


def capacity(
    boundary: FloatArray, *, radius: float, pads: PadConfig, requirement: float,
    inset: float = 0.0, holes: Sequence[FloatArray] = (),
) -> int:  # fmt: skip
    """How many cells of ``radius`` the area holds at the densest lattice."""
    densest = 2.0 * footprint_m(radius, pads) + requirement
    reach = footprint_m(radius, pads)
    return len(lattice(_region(boundary, radius, inset, holes, reach), densest))


def tile(
    boundary: FloatArray, *, cells: int, radius: float, pads: PadConfig, requirement: float,
    inset: float = 0.0, site: tuple[float, float] = (0.0, 0.0), holes: Sequence[FloatArray] = (),
) -> Tiling:  # fmt: skip
    """Centres for ``cells`` cells of ``radius`` inside the area ``boundary`` (an ENU ring)
    and outside its ``holes``: the widest hexagonal lattice that still holds them all."""
    foot = footprint_m(radius, pads)
    region = _region(boundary, radius, inset, holes, foot)
    densest = 2.0 * foot + requirement
    capacity = len(lattice(region, densest))
    if capacity < cells:
        raise PlanError(
            f"the area holds {capacity} cells of radius {radius:g} m at the densest lattice "
            f"({densest:.1f} m between centres: twice the {foot:g} m a cell and its pads take, "
            f"plus the {requirement:g} m requirement), and {cells} are needed: enlarge the "
            "area, put more drones in each cell, or shrink the cells (`ocu plan --advise`)"
        )
    lo, hi = densest, max(densest, 2.0 * math.hypot(*np.ptp(boundary, axis=0)))
    for _ in range(_SEARCH_STEPS):  # the widest pitch that holds them (count ~ 1 / pitch^2)
        mid = 0.5 * (lo + hi)
        if len(lattice(region, mid)) >= cells:
            lo = mid
        else:
            hi = mid
    points = lattice(region, lo)
    order = np.argsort(np.hypot(points[:, 0] - site[0], points[:, 1] - site[1]), kind="stable")
    return Tiling(
        centres=points[order[:cells]], pitch_m=lo, min_pitch_m=densest, capacity=capacity,
        footprint_m=foot,
    )  # fmt: skip


def tiled_cells(cfg: MissionConfig, tiling: Tiling) -> list[Cell]:
    """The cells of a tiling: cell ``c`` flies drones ``c * k`` to ``c * k + k - 1``."""
    assert cfg.cells is not None
    radius = cfg.cells.radius_m
    out = []
    for c, (x, y) in enumerate(tiling.centres.tolist()):
        xy = place_on_circle(center=(x, y), radius=radius, n=cfg.n, bearing_deg=cfg.bearing_deg)
        cell = Cell(
            index=c, k=cfg.k, n=cfg.n, first_drone=c * cfg.k, xy=xy, low=cfg.low_m,
            high=cfg.high_m, center=(x, y), radius=radius,
        )  # fmt: skip
        out.append(cell)
    return out


def coverage_share(
    boundary: FloatArray, vertices: FloatArray, distance: float, holes: Sequence[FloatArray] = ()
) -> float:
    """The share of the area (its holes left out) within ``distance`` of some vertex (plan
    view; each disc a 64-sided polygon, so the share is at most 0.2 % low)."""
    area = Polygon(boundary, list(holes)).buffer(0)
    if area.area <= 0.0 or len(vertices) == 0:
        return 0.0
    reach = shapely.union_all(shapely.buffer(shapely.points(vertices), distance, quad_segs=16))
    return float(area.intersection(reach).area / area.area)


def advise_tiling(
    base: MissionConfig, drones: int, *, k: int | None = None, n: int | None = None,
    radius: float | None = None,
) -> CellsAdvice:  # fmt: skip
    """Which cells carry ``drones`` over ``base``'s area at its altitudes and requirement:
    ``k``, ``n`` or ``radius`` where given, the advisor's choice where not."""
    frame = LocalFrame(base.site.lat, base.site.lon, 0.0)
    area = resolve_area(base.area, frame)
    inset = base.area.inset_m if base.area.polygon_geojson is not None else 0.0

    def holds(r: float) -> int:
        return capacity(
            area.boundary, radius=r, pads=base.pads, requirement=base.requirement_m, inset=inset,
            holes=area.holes,
        )  # fmt: skip

    return advise_cells(
        drones=drones, low=base.low_m, high=base.high_m, requirement=base.requirement_m,
        capacity=holds, ks=[k] if k is not None else range(3, 9),
        ns=(lambda _k: [n]) if n is not None else (lambda q: (2 * q, 3 * q, 4 * q)),
        radii=[radius] if radius is not None else RADII_M,
    )  # fmt: skip
