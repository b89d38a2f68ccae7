"""Coverage: when each vertex was last visited, by which drone, and its largest gap.

A vertex is visited low (j^1) by drone j mod k and high (j^2) by drone (j-1) mod k; either
pass counts as a visit. The largest gap is the longest time between two consecutive visits
seen since the mission started (persisted, so a restart keeps it). The OCU sees no visit
while it is down, so the first visit after a restart starts a fresh count rather than
reporting the whole outage as a gap nobody measured.

Gaps are **mission seconds**, as the vehicles fly them (:class:`ocu.fleet.clock.MissionClock`,
from their own clocks): on a stand-in slowed by a busy machine (x10 asked, x5.6 flown) the
configured speedup overstated every gap the page showed by nearly twice. Without a mission
clock, the configured speedup converts wall seconds (right at x1).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ocu.store import Database


@dataclass
class VertexCoverage:
    cell: int
    vertex: int
    last_at: float | None = None
    last_drone: int | None = None
    last_level: int | None = None
    largest_gap_s: float = 0.0
    low_at: float | None = None
    high_at: float | None = None
    low_drone: int | None = None
    high_drone: int | None = None

    def record(self, level: int, drone: int, at: float) -> None:
        if self.last_at is None or at >= self.last_at:
            self.last_at, self.last_drone, self.last_level = at, drone, level
        if level == 1:
            self.low_at, self.low_drone = at, drone
        else:
            self.high_at, self.high_drone = at, drone


class Coverage:
    def __init__(
        self,
        db: Database,
        vertices: list[tuple[int, int]],
        *,
        time_scale: float = 1.0,
        since: float = 0.0,
        mission: Callable[[float], float] | None = None,
    ) -> None:
        self._db = db
        self.since = since  #: when this process began watching (gaps from before are unknown)
        self.time_scale = time_scale  #: mission seconds per wall second (with no ``mission``)
        #: the mission time of a wall instant (the vehicles' clock); gaps are reported so
        self._mission = mission
        self._lock = threading.Lock()
        self.vertices = {key: VertexCoverage(*key) for key in vertices}
        for cell, vertex, level, drone, at in sorted(db.visits(), key=lambda r: r[4]):
            v = self.vertices.get((cell, vertex))
            if v is not None:
                v.record(level, drone, at)
        for key, gap in db.largest_gaps().items():
            if key in self.vertices:
                self.vertices[key].largest_gap_s = gap

    def visit(self, *, cell: int, vertex: int, level: int, drone: int, at: float) -> None:
        v = self.vertices.get((cell, vertex))
        if v is None:
            return
        with self._lock:
            seen = v.last_at is not None and v.last_at >= self.since
            gap = self._span(v.last_at, at) if seen and v.last_at is not None else None
            if gap is not None and gap > v.largest_gap_s:
                v.largest_gap_s = gap
            v.record(level, drone, at)
        self._db.record_visit(cell, vertex, level, drone, at, gap, v.largest_gap_s)

    def _span(self, start: float, end: float) -> float:
        """Mission seconds between two wall instants."""
        if self._mission is None:
            return (end - start) * self.time_scale
        return max(0.0, self._mission(end) - self._mission(start))

    def json(self, now: float) -> list[dict[str, Any]]:
        """Per vertex; times are wall-clock epochs, durations mission seconds."""
        return [
            {
                "cell": v.cell,
                "vertex": v.vertex,
                "last_visit": v.last_at,
                "since_s": None if v.last_at is None else self._span(v.last_at, now),
                "by_drone": v.last_drone,
                "level": v.last_level,
                "low_at": v.low_at,
                "low_drone": v.low_drone,
                "high_at": v.high_at,
                "high_drone": v.high_drone,
                "largest_gap_s": v.largest_gap_s,
            }
            for v in self.vertices.values()
        ]
