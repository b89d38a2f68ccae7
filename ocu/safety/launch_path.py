"""Clearance of a launch from somewhere other than the drone's pad (a spare replacing a lost
drone takes off where it stands).

The agent flies a launch the way it flies one from its pad (:mod:`ocu.safety.route`): straight
up to the low altitude L of its cell, then level to its first low waypoint i^1. From its own
pad that path is one of the plan's certified access legs; from anywhere else it is a new path,
so before the OCU binds a spare it measures that path against every leg the other drones may
be flying (their circulation and access legs) and compares it with the plan's requirement
(separation + 2 x corridor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocu.planning.geodesy import FloatArray
from ocu.planning.leg import LegKind
from ocu.planning.plan import Plan
from ocu.planning.timing import leg_seconds
from ocu.safety.segment import segment_distance


def pad_tolerance_m(plan: Plan) -> float:
    """Horizontally this close to its pad (the corridor the certificate allows each drone, at
    least half a metre), a launch flies the certified access legs."""
    return max(0.5, plan.config.corridor_m)


@dataclass(frozen=True, slots=True)
class LaunchPath:
    """The path a launch from ``start`` would fly, and its clearance."""

    drone: int
    start: tuple[float, float, float]  #: ENU of the airframe now
    from_pad: bool  #: within :func:`pad_tolerance_m` of its pad: the certified access legs
    min_m: float  #: the path's clearance from every other drone's legs (inf: no other legs)
    requirement_m: float
    nearest: str  #: which leg is nearest, for the operator
    seconds: float = 0.0  #: flying time from the takeoff to i^1 (the timing model's)

    @property
    def ok(self) -> bool:
        return self.from_pad or self.min_m >= self.requirement_m

    def describe(self) -> str:
        if self.from_pad:
            return f"launch from drone {self.drone}'s pad: its certified access legs"
        verdict = "clears" if self.ok else "is below the required"
        return (
            f"launch path from where it stands (up to L, then level to its first waypoint) "
            f"{verdict} {self.requirement_m:.2f} m: {self.min_m:.2f} m from {self.nearest}"
        )


def path_segments(plan: Plan, drone: int, start: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The two legs of drone ``drone``'s launch from ENU point ``start``, as (starts, ends) of
    shape (2, 3): straight up to L, then level to its first low waypoint i^1."""
    cell, i = plan.cell_of(drone)
    s = np.asarray(start, dtype=np.float64)
    above = np.array([s[0], s[1], cell.low])
    return np.array([s, above]), np.array([above, cell.low_point(i)])


def between_paths_m(a: tuple[FloatArray, FloatArray], b: tuple[FloatArray, FloatArray]) -> float:
    """The least distance between two launch paths (their :func:`path_segments`)."""
    (a0, a1), (b0, b1) = a, b
    d, _, _ = segment_distance(a0[:, None, :], a1[:, None, :], b0[None, :, :], b1[None, :, :])
    return float(d.min())


def launch_path(plan: Plan, drone: int, start: FloatArray) -> LaunchPath:
    """The clearance of drone ``drone``'s launch flown from ENU point ``start``."""
    pad = plan.pads[drone]
    s = np.asarray(start, dtype=np.float64)
    from_pad = float(np.hypot(*(s[:2] - pad[:2]))) <= pad_tolerance_m(plan)
    (_, above), (_, first) = path_segments(plan, drone, s)
    legs = plan.legs
    others = legs.owner != drone
    p0, p1 = legs.p0[others], legs.p1[others]
    best, name = np.inf, "no other leg"
    for a, b in ((s, above), (above, first)):
        d, _, _ = segment_distance(a[None, :], b[None, :], p0, p1)
        if d.size and float(d.min()) < best:
            j = int(np.argmin(d))
            idx = np.flatnonzero(others)[j]
            best = float(d[j])
            kind = LegKind(int(legs.kind[idx])).name.lower()
            name = f"drone {int(legs.owner[idx])}'s {kind} leg from vertex {int(legs.vertex[idx])}"
    seconds = float(leg_seconds(*path_segments(plan, drone, s), plan.config).sum())
    return LaunchPath(
        drone=drone, start=(float(s[0]), float(s[1]), float(s[2])), from_pad=from_pad,
        min_m=best, requirement_m=plan.requirement_m, nearest=name, seconds=seconds,
    )  # fmt: skip
