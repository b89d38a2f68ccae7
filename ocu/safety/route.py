"""The path a drone flies between two waypoint-table seqs, for its cross-track error.

The agent reports its leg as (``leg_from``, ``leg_to``) table seqs
(:mod:`ocu.planning.waypoint_table` for the layout). A circulation leg is the straight segment
between its two waypoints. The access legs go through the pad, which the table holds at pad
altitude Z, but are flown as the plan's TAKEOFF + TRANSIT legs: up (or down) above the pad and
level at the low altitude L. So

- pad -> pad (takeoff): the vertical segment from the pad up to L;
- pad -> low waypoint (launch): pad -> above the pad at L -> the waypoint;
- waypoint -> pad (return and landing): the waypoint -> above the pad at its altitude -> pad.

A drone launched from somewhere else (a spare where it stood: :mod:`ocu.safety.launch_path`)
flies its takeoff and launch from there: given that ``origin``, those two legs start at it.

A return the agent started mid-leg (rule 0: an emergency) has no planned path: no figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocu.planning.geodesy import FloatArray
from ocu.planning.plan import Plan
from ocu.planning.waypoint_table import agent_layout

Vec = tuple[float, float, float]


def segment_distance(p: Vec, a: Vec, b: Vec) -> float:
    """3-D distance from point p to the segment a-b (a point if a == b)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    apx, apy, apz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    ll = abx * abx + aby * aby + abz * abz
    t = 0.0 if ll == 0.0 else max(0.0, min(1.0, (apx * abx + apy * aby + apz * abz) / ll))
    dx, dy, dz = apx - t * abx, apy - t * aby, apz - t * abz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@dataclass(frozen=True, slots=True)
class Route:
    """A polyline of one or two straight segments."""

    points: tuple[Vec, ...]

    def distance(self, p: Vec) -> float:
        pts = self.points
        return min(segment_distance(p, pts[i], pts[i + 1]) for i in range(len(pts) - 1))


@dataclass(frozen=True, slots=True)
class Routes:
    """ENU positions of every seq of one cell's table, and the route between any two."""

    seq_points: tuple[Vec, ...]
    first_pad: int  #: seq of the cell's pad 0 (1 + 2n)
    pad_low: tuple[float, ...]  #: per pad (the cell's drone): the cell's low altitude L

    @classmethod
    def of(cls, plan: Plan, cell: int = 0) -> Routes:
        """ENU points at the seqs :func:`~ocu.planning.waypoint_table.agent_layout` gives."""
        c = plan.cells[cell]
        lay = agent_layout(plan, c.first_drone)
        pts: dict[int, Vec] = {0: (0.0, 0.0, 0.0)}  # home: the frame's origin at ground level
        for j in range(c.n):
            x, y = float(c.xy[j, 0]), float(c.xy[j, 1])
            pts[lay.low_seq(j)] = (x, y, float(c.low))
            pts[lay.high_seq(j)] = (x, y, float(c.high))
        first_pad = lay.pad_seq  # the cell's drone 0's; drone i's is first_pad + i
        for i in range(c.k):
            pad = plan.pads[c.first_drone + i]
            pts[first_pad + i] = (float(pad[0]), float(pad[1]), float(pad[2]))
        lows = (float(c.low),) * c.k
        return cls(tuple(pts[i] for i in range(len(pts))), first_pad, lows)

    @property
    def points(self) -> FloatArray:
        return np.array(self.seq_points, dtype=np.float64)

    def _is_pad(self, seq: int) -> bool:
        return seq >= self.first_pad

    def route(
        self,
        leg_from: int | None,
        leg_to: int | None,
        rule: int | None,
        origin: tuple[float, float] | None = None,
    ) -> Route | None:
        """The path of leg (from, to); None without a leg, or for seqs not in the table.
        ``origin``: the plan-view point the drone took off from, when it was not its pad."""
        n = len(self.seq_points)
        if leg_from is None or leg_to is None or not (0 < leg_from < n and 0 < leg_to < n):
            return None
        a, b = self.seq_points[leg_from], self.seq_points[leg_to]
        pad_a, pad_b = self._is_pad(leg_from), self._is_pad(leg_to)
        if pad_a and origin is not None:
            a = (origin[0], origin[1], a[2])
        if pad_a and pad_b:
            if leg_from != leg_to:
                return None
            low = self.pad_low[leg_from - self.first_pad]
            return Route((a, (a[0], a[1], low)))
        if pad_a:
            return Route((a, (a[0], a[1], b[2]), b))
        if pad_b:
            if rule == 0:
                return None  # an emergency return from mid-leg: no planned path
            return Route((a, (b[0], b[1], a[2]), b))
        return Route((a, b))
