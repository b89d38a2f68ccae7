"""A fence per drone: the inclusion polygon its autopilot holds, and what a breach would cost.

Each drone's autopilot gets an inclusion fence (MAV_MISSION_TYPE_FENCE, uploaded by
:mod:`ocu.preflight.fence`) around its cell's vertices and the cell's pads, and an altitude
ceiling (``FENCE_ALT_MAX``, a preflight parameter). The fence is ``margin`` outside the convex
hull of those points, where ``margin`` is the plan's requirement (separation + 2 corridors):

- a drone within its corridor stays at least separation + corridor inside it, so a fence never
  trips in certified flight;
- a drone that crosses it is at least the requirement away from every leg of its cell (the
  pads' takeoff and transit legs too: every pad of the cell is inside), so its
  breach action, landing where it is (:mod:`ocu.preflight.profile`: ``FENCE_ACTION`` 2), comes
  down clear of every drone of the cell flying its corridor.

The polygon is the intersection of half-planes, each tangent to the hull grown by the margin, so
it contains that grown hull whatever the cell's shape and has few vertices (ArduCopter stores
69): one along each of the hull's longest edges (so a long straight side is not cut across) and
``SIDES`` evenly turned ones around its corners. How much wider than the grown hull it is
(``wide_m``) is measured too. Both figures are measured on the polygon actually built, not
assumed: ``inner_m``, the least plan-view distance from the drone's own legs and pad to the
fence's edge; ``breach_m``, the least distance from a landing just outside the fence (a
vertical from the ceiling to the ground anywhere on its edge) to any *other* drone's leg. Legs
lie between the ground and the ceiling, so that distance is the plan-view distance from the
edge to the leg's track (zero where a track crosses it: another drone's access leg from a pad
outside this drone's fence, for example).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from ocu.config import MissionConfig
from ocu.errors import PlanError
from ocu.planning.plan import Plan

FloatArr = np.ndarray[Any, np.dtype[np.float64]]
SIDES = 32  #: evenly turned half-planes (the rounded corners of the grown hull)
MAX_VERTICES = 69  #: ArduCopter 4.5.5 SITL stores one polygon of 69 points, not of 70


@dataclass(frozen=True)
class Fence:
    """One drone's inclusion fence and its measured figures."""

    drone: int
    ring: FloatArr  #: (m, 2) ENU vertices, counter-clockwise, not closed (m <= MAX_VERTICES)
    latlon: FloatArr  #: (m, 2) the same in degrees
    ceiling_m: float  #: the altitude fence above home (FENCE_ALT_MAX)
    margin_m: float  #: the distance asked for between the hull and the fence
    wide_m: float  #: how far the fence's farthest point is outside the grown hull
    inner_m: float  #: least plan-view distance from the drone's own legs and pad to the edge
    breach_m: float  #: least distance from a landing on the edge to another drone's leg
    breach_leg: int | None  #: the leg of that distance (index in plan.legs)

    def json(self, plan: Plan) -> dict[str, Any]:
        legs = plan.legs
        near = None
        if self.breach_leg is not None:
            i = self.breach_leg
            near = {"leg": i, "drone": int(legs.owner[i]), "what": legs.describe(i)}
        return {
            "drone": self.drone, "vertices": [[float(a), float(b)] for a, b in self.latlon],
            "ceiling_m": self.ceiling_m, "margin_m": self.margin_m,
            "wide_m": round(self.wide_m, 3),
            "inner_m": round(self.inner_m, 3), "breach_m": round(self.breach_m, 3),
            "breach_near": near, "breach_safe": self.breach_safe(plan),
        }  # fmt: skip

    def breach_safe(self, plan: Plan) -> bool:
        """Does a landing anywhere on the fence's edge keep the plan's requirement?"""
        return self.breach_m >= plan.requirement_m - 1e-6

    def contains(self, xy: FloatArr) -> bool:
        """Is the plan-view point ``xy`` (ENU) inside the fence?"""
        return bool(shapely.Polygon(self.ring).contains(shapely.Point(xy[0], xy[1])))


def ceiling_m(config: MissionConfig) -> float:
    """The altitude fence (``FENCE_ALT_MAX``, set by the preflight): the legal ceiling, or the
    high legs plus their corridor where that is higher (a lower fence would fire on a certified
    leg)."""
    return max(config.ceiling_m, config.high_m + config.corridor_m)


def _tangent_polygon(points: FloatArr, margin: float, sides: int) -> FloatArr:
    """The polygon of half-planes ``x . u_i <= max_p(p . u_i) + margin``: ``sides`` evenly
    turned directions and the outward normals of the hull's longest edges, at most
    MAX_VERTICES in all."""
    theta = list((np.arange(sides) + 0.5) * (2.0 * math.pi / sides))
    hull = shapely.MultiPoint(points).convex_hull
    if isinstance(hull, shapely.Polygon):
        ring = np.asarray(shapely.geometry.polygon.orient(hull, 1.0).exterior.coords)[:-1]
        edge = np.roll(ring, -1, axis=0) - ring
        longest = np.argsort(-np.hypot(edge[:, 0], edge[:, 1]))[: MAX_VERTICES - sides]
        # counter-clockwise ring: the outward normal of an edge points to its right
        theta += [math.atan2(-edge[i, 0], edge[i, 1]) % (2.0 * math.pi) for i in longest]
    angles = np.sort(np.asarray(theta) % (2.0 * math.pi))
    apart = np.diff(angles, append=angles[0] + 2.0 * math.pi) > 1e-6
    angles = angles[apart]  # (an edge's normal on an even direction: one line, not two)
    u = np.column_stack([np.cos(angles), np.sin(angles)])
    h = (points @ u.T).max(axis=0) + margin
    # vertex i: where the lines of half-planes i and i + 1 meet
    u2, h2 = np.roll(u, -1, axis=0), np.roll(h, -1)
    det = u[:, 0] * u2[:, 1] - u[:, 1] * u2[:, 0]
    x = (h * u2[:, 1] - h2 * u[:, 1]) / det
    y = (u[:, 0] * h2 - u2[:, 0] * h) / det
    return np.column_stack([x, y])


def _tracks(plan: Plan) -> Any:
    """Every leg's plan-view track (a point for a vertical leg), once per plan."""
    cached = plan.__dict__.get("_fence_tracks")
    if cached is None:
        legs = plan.legs
        coords = np.stack([legs.p0[:, :2], legs.p1[:, :2]], axis=1)
        cached = shapely.linestrings(coords)
        plan.__dict__["_fence_tracks"] = cached
    return cached


def fence_for(
    plan: Plan, drone: int, *, margin_m: float | None = None, start: FloatArr | None = None
) -> Fence:
    """Drone ``drone``'s fence in ``plan`` (margin: the plan's requirement unless given).

    ``start``: where the airframe stands when it launches off the pad (a spare carried out, a
    drone that landed elsewhere): the fence holds it too, or the autopilot would refuse to arm
    there (its launch path was judged clear by :mod:`ocu.safety.launch_path`)."""
    cell, _ = plan.cell_of(drone)
    margin = plan.requirement_m if margin_m is None else margin_m
    if margin <= plan.config.corridor_m:
        raise PlanError(
            f"a fence {margin:g} m outside the legs is inside the corridor "
            f"({plan.config.corridor_m:g} m): certified flight would breach it"
        )
    pad = plan.pads[drone, :2]
    pads = plan.pads[cell.first_drone : cell.first_drone + cell.k, :2]
    points = np.vstack([cell.xy, pads] + ([] if start is None else [np.asarray(start)[None, :2]]))
    ring = _tangent_polygon(points, margin, SIDES)
    poly = shapely.Polygon(ring)
    edge = poly.exterior
    grown = shapely.MultiPoint(points).convex_hull.buffer(margin, quad_segs=32)
    wide = float(np.max(shapely.distance(grown, shapely.points(ring))))
    legs = plan.legs
    tracks = _tracks(plan)
    mine = np.flatnonzero(legs.owner == drone)  # what this drone flies: its cycle and access
    inside = shapely.contains(poly, tracks[mine]) if len(mine) else np.ones(0, bool)
    inner = min(
        float(shapely.distance(edge, shapely.Point(*pad))),
        float(np.min(shapely.distance(edge, tracks[mine]))) if len(mine) else math.inf,
    )
    if start is not None:  # its launch from there is its own first leg
        inner = min(inner, float(shapely.distance(edge, shapely.Point(*np.asarray(start)[:2]))))
    if not bool(np.all(inside)) or not poly.contains(shapely.Point(*pad)):
        inner = 0.0  # cannot happen for a hull grown by a margin > 0: said, not assumed
    others = np.flatnonzero(legs.owner != drone)
    breach, leg = math.inf, None
    if len(others):
        d = shapely.distance(edge, tracks[others])
        at = int(np.argmin(d))
        breach, leg = float(d[at]), int(others[at])
    latlon = plan.frame.to_geodetic(np.column_stack([ring, np.zeros(len(ring))]))[:, :2]
    return Fence(
        drone=drone, ring=ring, latlon=np.asarray(latlon, dtype=np.float64),
        ceiling_m=ceiling_m(plan.config), margin_m=margin, wide_m=wide, inner_m=inner,
        breach_m=breach, breach_leg=leg,
    )  # fmt: skip
