"""The plan: H_{n+1} placed on the map — cells, vertices, waypoints, pads and legs.

Algorithm 1, steps 1-3: label the vertices, add the maintenance site, build the circulant and
place it over the area of interest. Pure data; the clearance certificate lives in
:mod:`ocu.safety`.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from pymap3d.haversine import anglesep

from firmware_rules import RuleError, check_swarm
from ocu.config import MissionConfig
from ocu.errors import NotInPlan, PlanError
from ocu.planning.area import Area, polygon_ring, resolve_area
from ocu.planning.cell import Cell
from ocu.planning.geodesy import FloatArray, LocalFrame
from ocu.planning.leg import IntArray, LegKind, LegSet
from ocu.planning.pads import place_pads
from ocu.planning.tiling import Tiling, tile, tiled_cells
from ocu.planning.vertex import place_on_circle

_MIN_LEG_M = 1e-6  # shorter legs are points a drone does not travel (e.g. pad at altitude L)


@dataclass(frozen=True)
class Plan:
    """A complete mission plan in one local ENU frame centred on the maintenance site."""

    config: MissionConfig
    frame: LocalFrame
    area: Area
    cells: tuple[Cell, ...]
    pads: FloatArray  #: (drones, 3) pad positions by global drone index
    edits: tuple[tuple[int, int, float, float], ...] = field(default=())  #: (cell, j, lat, lon)
    tiling: Tiling | None = None  #: where the cells stand, for a plan of many cells

    @cached_property
    def drones(self) -> int:
        return sum(c.k for c in self.cells)

    @property
    def requirement_m(self) -> float:
        return self.config.requirement_m

    def cell_of(self, drone: int) -> tuple[Cell, int]:
        """(cell, swarm ID within it) of a global drone index (a bisection: the safety
        monitor asks for every position)."""
        if 0 <= drone < self.drones:
            c = self.cells[bisect_right(self._first_drones, drone) - 1]
            return c, drone - c.first_drone
        raise PlanError(f"drone {drone} is not in this plan (0..{self.drones - 1})")

    @cached_property
    def _first_drones(self) -> list[int]:
        return [c.first_drone for c in self.cells]

    # -- legs -------------------------------------------------------------------------------
    @cached_property
    def legs(self) -> LegSet:
        """Every leg of the plan: per cell a1 then a2 legs, then every drone's access legs."""
        p0s, p1s, kinds, owners, cellv, tails, heads = [], [], [], [], [], [], []
        for c in self.cells:
            a1s, a1e, a2s, a2e = c.leg_endpoints()
            j = np.arange(c.n)
            for kind, s, e, head in (
                (LegKind.A1, a1s, a1e, (j + 1) % c.n),
                (LegKind.A2, a2s, a2e, (j + c.m) % c.n),
            ):
                p0s.append(s)
                p1s.append(e)
                kinds.append(np.full(c.n, int(kind)))
                owner = j % c.k if kind is LegKind.A1 else (j - 1) % c.k
                owners.append(owner + c.first_drone)
                cellv.append(np.full(c.n, c.index))
                tails.append(j)
                heads.append(head)
        access = self._access_legs()
        p0s.append(access[0])
        p1s.append(access[1])
        kinds.append(access[2])
        owners.append(access[3])
        cellv.append(access[4])
        tails.append(access[5])
        heads.append(access[5])
        return LegSet(
            p0=np.concatenate(p0s).astype(np.float64),
            p1=np.concatenate(p1s).astype(np.float64),
            kind=np.concatenate(kinds).astype(np.int64),
            owner=np.concatenate(owners).astype(np.int64),
            cell=np.concatenate(cellv).astype(np.int64),
            vertex=np.concatenate(tails).astype(np.int64),
            head=np.concatenate(heads).astype(np.int64),
        )

    def _access_legs(self) -> tuple[FloatArray, FloatArray, IntArray, IntArray, IntArray, IntArray]:
        p0, p1, kind, owner, cell, vertex = [], [], [], [], [], []
        for c in self.cells:
            for i in range(c.k):
                g = c.first_drone + i
                pad = self.pads[g]
                above = np.array([pad[0], pad[1], c.low])
                first = c.low_point(i)
                for k_, s, e in ((LegKind.TAKEOFF, pad, above), (LegKind.TRANSIT, above, first)):
                    if np.linalg.norm(e - s) < _MIN_LEG_M:
                        continue
                    p0.append(s)
                    p1.append(e)
                    kind.append(int(k_))
                    owner.append(g)
                    cell.append(c.index)
                    vertex.append(i)
        empty3 = np.zeros((0, 3))
        return (
            np.array(p0).reshape(-1, 3) if p0 else empty3,
            np.array(p1).reshape(-1, 3) if p1 else empty3,
            np.array(kind, dtype=np.int64),
            np.array(owner, dtype=np.int64),
            np.array(cell, dtype=np.int64),
            np.array(vertex, dtype=np.int64),
        )

    @cached_property
    def _cell_leg_base(self) -> dict[int, int]:
        base, out = 0, {}
        for c in self.cells:
            out[c.index] = base
            base += 2 * c.n
        return out

    def cell_legs(self, cell_index: int) -> IntArray:
        """Indices of a cell's a1 legs (vertex order), then its a2 legs."""
        base = self._cell_leg_base[cell_index]
        return np.arange(base, base + 2 * self.cells[cell_index].n, dtype=np.int64)

    @cached_property
    def cell_discs(self) -> tuple[FloatArray, FloatArray]:
        """(centres (cells, 2), reach (cells,)): every vertex of cell c, so every a1/a2 leg
        of it in plan view, lies within ``reach[c]`` of ``centres[c]``."""
        centres = np.array([c.center for c in self.cells], dtype=np.float64).reshape(-1, 2)
        reach = np.array(
            [float(np.max(np.hypot(*(c.xy - np.asarray(c.center)).T))) for c in self.cells]
        )
        return centres, reach

    def cells_near(self, cell_index: int, distance: float) -> IntArray:
        """The cells (this one too) whose a1/a2 legs may come within ``distance`` of cell
        ``cell_index``'s, judged by their discs."""
        centres, reach = self.cell_discs
        gap = np.hypot(*(centres - centres[cell_index]).T) - reach - reach[cell_index]
        return np.flatnonzero(gap <= distance).astype(np.int64)

    def legs_touching(self, cell_index: int, j: int) -> IntArray:
        """Indices of every leg with an end at vertex j of a cell (what moving j changes)."""
        c = self.cells[cell_index]
        base = self._cell_leg_base[cell_index]
        n, m = c.n, c.m
        idx = [base + j, base + (j - 1) % n, base + n + j, base + n + (j - m) % n]
        if j < c.k:
            transit = self._transit_leg.get(c.first_drone + j)
            if transit is not None:
                idx.append(transit)
        return np.array(sorted(set(idx)), dtype=np.int64)

    @cached_property
    def _transit_leg(self) -> dict[int, int]:
        """Drone -> index of its transit leg (the access leg that ends at its first vertex)."""
        legs = self.legs
        where = np.flatnonzero(legs.kind == int(LegKind.TRANSIT))
        return {int(legs.owner[i]): int(i) for i in where}

    # -- edits --------------------------------------------------------------------------------
    def with_vertex(self, cell_index: int, j: int, lat: float, lon: float) -> Plan:
        """A new plan with vertex j of a cell moved to (lat, lon); pads stay where they are."""
        return self.moved_vertex(cell_index, j, lat, lon)[0]

    def moved_vertex(
        self, cell_index: int, j: int, lat: float, lon: float
    ) -> tuple[Plan, IntArray]:
        """:meth:`with_vertex`, also returning the indices of the legs that moved."""
        if not 0 <= cell_index < len(self.cells):
            raise NotInPlan(f"cell {cell_index} does not exist (0..{len(self.cells) - 1})")
        c = self.cells[cell_index]
        if not 0 <= j < c.n:
            raise NotInPlan(f"vertex {j} does not exist (0..{c.n - 1})")
        xy = self.frame.to_enu(lat, lon)
        cells = list(self.cells)
        moved = c.with_vertex(j, (float(xy[0]), float(xy[1])))
        cells[cell_index] = moved
        new = replace(self, cells=tuple(cells), edits=(*self.edits, (cell_index, j, lat, lon)))
        idx = self.legs_touching(cell_index, j)
        # derive the new legs from the old ones: O(changed legs)
        p0, p1 = new._endpoints(idx, self.legs)
        new.__dict__["legs"] = self.legs.with_points(idx, p0, p1)
        new.__dict__["_cell_leg_base"] = self._cell_leg_base
        new.__dict__["_transit_leg"] = self._transit_leg
        if len(self.cells) > 1:  # one cell's disc changed: O(cells) copies, not a rebuild
            centres, reach = self.cell_discs
            reach = reach.copy()
            reach[cell_index] = float(np.max(np.hypot(*(moved.xy - np.asarray(c.center)).T)))
            new.__dict__["cell_discs"] = (centres, reach)
        return new, idx

    def _endpoints(self, idx: IntArray, legs: LegSet) -> tuple[FloatArray, FloatArray]:
        """Start and end points of legs ``idx`` (of layout ``legs``) from this plan's vertices."""
        p0 = legs.p0[idx].copy()
        p1 = legs.p1[idx].copy()
        for row, leg in enumerate(idx):
            c = self.cells[int(legs.cell[leg])]
            kind, tail, head = int(legs.kind[leg]), int(legs.vertex[leg]), int(legs.head[leg])
            if kind == LegKind.A1:
                p0[row], p1[row] = c.low_point(tail), c.high_point(head)
            elif kind == LegKind.A2:
                p0[row], p1[row] = c.high_point(tail), c.low_point(head)
            elif kind == LegKind.TRANSIT:
                p1[row] = c.low_point(head)
        return p0, p1

    # -- geodetic views -----------------------------------------------------------------------
    def vertex_latlon(self, cell_index: int = 0) -> FloatArray:
        """(n, 2) lat, lon of a cell's vertices."""
        c = self.cells[cell_index]
        enu = np.column_stack([c.xy, np.zeros(c.n)])
        return self.frame.to_geodetic(enu)[:, :2]

    def pads_geodetic(self) -> FloatArray:
        """(drones, 3) lat, lon, relative altitude of the pads."""
        return self.frame.to_geodetic(self.pads)


EARTH_RADIUS_M = 6_371_008.8  #: mean radius: the reach check needs no better


def _site_to_area_m(cfg: MissionConfig) -> float:
    """Great-circle distance from the site to the area's farthest corner (or circle edge):
    judged before the area is put in the site's local frame, which holds near the site only
    (an area on the other side of the Earth has no place in it)."""
    area = cfg.area
    if area.polygon_geojson is None:
        assert area.center is not None and area.radius_m is not None
        lon, lat, extra = np.array([area.center.lon]), np.array([area.center.lat]), area.radius_m
    else:
        ring = polygon_ring(area.polygon_geojson)
        lon, lat, extra = ring[:, 0], ring[:, 1], 0.0
    angle = np.radians(anglesep(cfg.site.lon, cfg.site.lat, lon, lat))
    return float(np.max(angle)) * EARTH_RADIUS_M + extra


def build_plan(cfg: MissionConfig) -> Plan:
    """Algorithm 1 steps 1-3 for a mission configuration: one cell on the area's inscribed
    circle, or many cells tiling the area (``cfg.cells``, :mod:`ocu.planning.tiling`)."""
    try:
        check_swarm(cfg.k, cfg.n)
    except RuleError as exc:
        raise PlanError(str(exc)) from None
    frame = LocalFrame(cfg.site.lat, cfg.site.lon, 0.0)
    far_m = _site_to_area_m(cfg)
    if far_m > cfg.reach_m:
        raise PlanError(
            f"the area reaches {far_m / 1000:.1f} km from the maintenance site, beyond reach_m "
            f"= {cfg.reach_m:g} m: put the site beside the area (or raise reach_m to what your "
            "drones fly out and back on one battery)"
        )
    area = resolve_area(cfg.area, frame)
    if cfg.cells is not None:
        tiling = tile(
            area.boundary, cells=cfg.cells.drones // cfg.k, radius=cfg.cells.radius_m,
            pads=cfg.pads, requirement=cfg.requirement_m,
            inset=cfg.area.inset_m if cfg.area.polygon_geojson is not None else 0.0,
            holes=area.holes,
        )  # fmt: skip
        cells = tiled_cells(cfg, tiling)
        pads = place_pads(cells, cfg.pads, (0.0, 0.0))
        return Plan(config=cfg, frame=frame, area=area, cells=tuple(cells), pads=pads,
                    tiling=tiling)  # fmt: skip
    circle = area.circle
    xy = place_on_circle(
        center=circle.center, radius=circle.radius, n=cfg.n, bearing_deg=cfg.bearing_deg
    )
    cell = Cell(
        index=0,
        k=cfg.k,
        n=cfg.n,
        first_drone=0,
        xy=xy,
        low=cfg.low_m,
        high=cfg.high_m,
        center=circle.center,
        radius=circle.radius,
    )
    pads = place_pads([cell], cfg.pads, (0.0, 0.0))
    return Plan(config=cfg, frame=frame, area=area, cells=(cell,), pads=pads)
