"""Coverage: when each vertex was last visited, by which drone, and its largest gap.

A vertex is visited low (j^1) by drone j mod k and high (j^2) by drone (j-1) mod k; either
pass counts as a visit. The largest gap is the longest time between two consecutive visits
seen since the mission started (persisted, so a restart keeps it).
"""

from __future__ import annotations

import threading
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


class Coverage:
    def __init__(
        self, db: Database, vertices: list[tuple[int, int]], *, time_scale: float = 1.0
    ) -> None:
        self._db = db
        self.time_scale = time_scale  #: mission seconds per wall second (gaps are reported so)
        self._lock = threading.Lock()
        self.vertices = {key: VertexCoverage(*key) for key in vertices}
        gaps = db.largest_gaps()
        for cell, vertex, level, drone, at in db.visits():
            v = self.vertices.get((cell, vertex))
            if v is None:
                continue
            if level == 1:
                v.low_at = at
            else:
                v.high_at = at
            if v.last_at is None or at > v.last_at:
                v.last_at, v.last_drone, v.last_level = at, drone, level
        for key, gap in gaps.items():
            if key in self.vertices:
                self.vertices[key].largest_gap_s = gap

    def visit(self, *, cell: int, vertex: int, level: int, drone: int, at: float) -> None:
        v = self.vertices.get((cell, vertex))
        if v is None:
            return
        with self._lock:
            gap = None if v.last_at is None else at - v.last_at
            if gap is not None and gap > v.largest_gap_s:
                v.largest_gap_s = gap
            v.last_at, v.last_drone, v.last_level = at, drone, level
            if level == 1:
                v.low_at = at
            else:
                v.high_at = at
        self._db.record_visit(cell, vertex, level, drone, at, gap, v.largest_gap_s)

    def json(self, now: float) -> list[dict[str, Any]]:
        """Per vertex; times are wall-clock epochs, durations mission seconds."""
        k = self.time_scale
        return [
            {
                "cell": v.cell,
                "vertex": v.vertex,
                "last_visit": v.last_at,
                "since_s": None if v.last_at is None else (now - v.last_at) * k,
                "by_drone": v.last_drone,
                "level": v.last_level,
                "low_at": v.low_at,
                "high_at": v.high_at,
                "largest_gap_s": v.largest_gap_s * k,
            }
            for v in self.vertices.values()
        ]
