"""Landing in place: the clearance of the failsafe path the preflight profile chooses.

When a drone cannot hold a certified path (a critical battery, no position estimate, GPS lost,
a fence breach) its autopilot lands where it is (:mod:`ocu.preflight.profile`): it goes
straight down from wherever it is on its legs. The certificate says nothing about that path.
A circulant plan crosses its legs in plan view (the altitudes keep them apart), so the descent
from a high leg passes through the low legs below it. This module measures that: every leg is
sampled every ``step_m``; from each sample the vertical segment down to the ground is compared
with every other drone's legs (candidates from a plan-view STRtree within the requirement, then
the exact distance, convex along the other leg). The report says from what share of the route
a descent keeps the plan's requirement (separation + 2 corridors) from every other drone's
legs, the closest descent, and where: a descent from anywhere else is safe only if the drone
whose leg is below is not there at that moment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from ocu.planning.leg import LegKind, LegSet
from ocu.planning.plan import Plan
from ocu.safety.search import footprints

FloatArr = np.ndarray[Any, np.dtype[np.float64]]
STEP_M = 2.0  #: the sampling step along every leg (finer than any separation)
MAX_SAMPLES = 40_000  #: past this the step grows (the report says the step used)
CHUNK = 2_000  #: samples whose candidate pairs are measured at once


def descent_distance(q: FloatArr, a: FloatArr, b: FloatArr, floor: float = 0.0) -> FloatArr:
    """Distance from each vertical segment ``{(q_x, q_y, z): floor <= z <= q_z}`` to each
    segment ``a``-``b`` (row by row; arrays of shape (N, 3)).

    Along the segment, ``s(t) = a + t (b - a)``, the squared distance is the plan-view part,
    a quadratic in t, plus the square of the height outside ``[floor, q_z]``, a hinge: convex
    and quadratic on each of at most three pieces. Its minimum is at an end, at a piece's
    boundary or at a piece's own vertex, all candidates here, so it is exact.
    """
    d = b - a
    u, v = a[:, :2] - q[:, :2], d[:, :2]
    uv, vv = np.sum(u * v, axis=1), np.sum(v * v, axis=1)
    dz = d[:, 2]

    def f(t: FloatArr) -> FloatArr:
        z = a[:, 2] + t * dz
        h = np.maximum(z - q[:, 2], 0.0) + np.maximum(floor - z, 0.0)
        return np.asarray(np.sum((u + t[:, None] * v) ** 2, axis=1) + h**2)

    def vertex(c: FloatArr, slope: FloatArr) -> FloatArr:
        den = vv + slope**2
        safe = np.where(den > 1e-12, den, 1.0)
        return np.asarray(np.where(den > 1e-12, -(uv + c * slope) / safe, 0.0))

    with np.errstate(divide="ignore", invalid="ignore"):
        flat = np.abs(dz) < 1e-12
        cross_top = np.where(flat, 0.0, (q[:, 2] - a[:, 2]) / np.where(flat, 1.0, dz))
        cross_floor = np.where(flat, 0.0, (floor - a[:, 2]) / np.where(flat, 1.0, dz))
    zero = np.zeros(len(q))
    candidates = [
        zero, zero + 1.0, cross_top, cross_floor,
        vertex(a[:, 2] - q[:, 2], dz), vertex(zero, zero), vertex(floor - a[:, 2], -dz),
    ]  # fmt: skip
    best = np.minimum.reduce([f(np.clip(t, 0.0, 1.0)) for t in candidates])
    return np.asarray(np.sqrt(np.maximum(best, 0.0)))


@dataclass(frozen=True, slots=True)
class DescentReport:
    """Landing in place from every sampled point of every leg, against other drones' legs."""

    requirement_m: float
    step_m: float
    samples: int
    clear: int  #: samples whose descent keeps the requirement from every other drone's leg
    min_m: float  #: the closest descent (inf: no other drone's leg near any descent)
    leg: int  #: the leg it descends from (-1: none)
    other: int  #: the other drone's leg it comes closest to (-1: none)
    at: tuple[float, float, float]  #: the point it descends from (ENU metres)

    @property
    def clear_share(self) -> float:
        return self.clear / self.samples if self.samples else 1.0

    @property
    def safe(self) -> bool:
        return self.clear == self.samples

    def words(self, legs: LegSet) -> str:
        if self.safe:
            return (
                f"landing in place keeps {self.requirement_m:g} m from every other drone's "
                f"legs from anywhere on the route (closest {self.min_m:.1f} m)"
            )
        return (
            f"landing in place keeps {self.requirement_m:g} m from every other drone's legs from "
            f"{100 * self.clear_share:.0f} % of the route only: from the rest it descends within "
            f"reach of a leg below (closest {self.min_m:.1f} m, drone {int(legs.owner[self.leg])}"
            f"'s {_name(legs, self.leg)} over drone {int(legs.owner[self.other])}'s "
            f"{_name(legs, self.other)}), safe there only if that drone is not below then"
        )

    def json(self, legs: LegSet) -> dict[str, Any]:
        return {
            "action": "land in place", "requirement_m": self.requirement_m,
            "step_m": self.step_m, "samples": self.samples,
            "clear_share": round(self.clear_share, 4), "safe": self.safe,
            "min_m": None if math.isinf(self.min_m) else round(self.min_m, 3),
            "at": [round(v, 2) for v in self.at], "words": self.words(legs),
        }  # fmt: skip


def _name(legs: LegSet, i: int) -> str:
    kind = LegKind(int(legs.kind[i])).name.lower()
    return f"{kind} leg {int(legs.vertex[i])}->{int(legs.head[i])}"


def descent_clearance(
    plan: Plan, *, step_m: float = STEP_M, max_samples: int = MAX_SAMPLES
) -> DescentReport:
    """Measure landing in place from the whole route of every drone (see the module). The
    step grows past ``step_m`` when the route is longer than ``max_samples`` steps (a big
    swarm's legs all cross its centre, each sample near hundreds of them); every leg's ends,
    the vertices, are always sampled, and the report says the step used."""
    legs = plan.legs
    req = plan.requirement_m
    lengths = np.linalg.norm(legs.p1 - legs.p0, axis=1)
    step = max(step_m, float(lengths.sum()) / max_samples)
    counts = np.maximum(2, np.ceil(lengths / step).astype(np.int64) + 1)
    leg_of = np.repeat(np.arange(len(legs)), counts)
    t = np.concatenate([np.linspace(0.0, 1.0, int(c)) for c in counts])
    q = legs.p0[leg_of] + t[:, None] * (legs.p1 - legs.p0)[leg_of]
    tree = shapely.STRtree(footprints(legs.p0, legs.p1))
    per_sample = np.full(len(q), np.inf)
    best = (math.inf, -1, -1, -1)  # distance, sample, its leg, the other leg
    for start in range(0, len(q), CHUNK):  # bounded memory: pairs per chunk, not per plan
        rows = np.arange(start, min(start + CHUNK, len(q)))
        hit = tree.query(shapely.points(q[rows, :2]), predicate="dwithin", distance=req)
        s, j = rows[hit[0]], hit[1]
        keep = legs.owner[j] != legs.owner[leg_of[s]]
        s, j = s[keep], j[keep]
        if s.size == 0:
            continue
        dist = descent_distance(q[s], legs.p0[j], legs.p1[j])
        np.minimum.at(per_sample, s, dist)
        k = int(np.argmin(dist))
        if dist[k] < best[0]:
            best = (float(dist[k]), int(s[k]), int(leg_of[s[k]]), int(j[k]))
    clear = int(np.count_nonzero(per_sample >= req - 1e-9))
    at = q[best[1]] if best[1] >= 0 else np.zeros(3)
    return DescentReport(
        req, step, len(q), clear, best[0], best[2], best[3],
        (float(at[0]), float(at[1]), float(at[2])),
    )  # fmt: skip
