"""A cell: one circulant G_n(1, k-1) with its k drones, vertices and waypoints.

A mission holds one or more independent cells (a large swarm is planned as many cells); drone
``i`` of a cell has the global index ``cell.first_drone + i``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from firmware_rules import Waypoint, cycle
from ocu.planning.geodesy import FloatArray


@dataclass(frozen=True, slots=True)
class Cell:
    """One circulant cell. ``xy`` are the vertex positions (ENU metres), CCW order."""

    index: int
    k: int
    n: int
    first_drone: int
    xy: FloatArray  #: (n, 2)
    low: float  #: altitude L of the j^1 waypoints (m above home)
    high: float  #: altitude H of the j^2 waypoints
    center: tuple[float, float]
    radius: float

    @property
    def m(self) -> int:
        """The second jump a2 = k - 1."""
        return self.k - 1

    def low_point(self, j: int) -> FloatArray:
        return np.array([self.xy[j, 0], self.xy[j, 1], self.low])

    def high_point(self, j: int) -> FloatArray:
        return np.array([self.xy[j, 0], self.xy[j, 1], self.high])

    def point(self, wp: Waypoint) -> FloatArray:
        """ENU position of a circulation waypoint of this cell."""
        return self.low_point(wp.vertex) if int(wp.level) == 1 else self.high_point(wp.vertex)

    def cycle(self, drone_id: int) -> list[Waypoint]:
        """Drone ``drone_id``'s cycle, derived by running the flying rules."""
        return cycle(drone_id=drone_id, k=self.k, n=self.n)

    def with_vertex(self, j: int, xy: tuple[float, float]) -> Cell:
        moved = self.xy.copy()
        moved[j] = xy
        return replace(self, xy=moved)

    def leg_endpoints(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(a1 start, a1 end, a2 start, a2 end), each (n, 3): legs leaving vertex j at row j."""
        n, m = self.n, self.m
        j = np.arange(n)
        low = np.column_stack([self.xy, np.full(n, self.low)])
        high = np.column_stack([self.xy, np.full(n, self.high)])
        return low, high[(j + 1) % n], high, low[(j + m) % n]
