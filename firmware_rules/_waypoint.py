"""Waypoints of H_{n+1}: two per vertex of G_n(1, k-1) plus the maintenance site.

Vertex j of the circulant has a low waypoint j^1 (altitude L) and a high waypoint j^2
(altitude H). The maintenance vertex v_n is where every drone launches and lands.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Level(enum.IntEnum):
    """Which of the waypoints of a vertex: the paper's superscript."""

    PAD = 0  #: the maintenance site v_n (pad altitude Z)
    LOW = 1  #: j^1, altitude L
    HIGH = 2  #: j^2, altitude H


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A waypoint of H_{n+1}: ``Waypoint(j, Level.LOW)`` is the paper's j^1."""

    vertex: int
    level: Level

    @property
    def is_maintenance(self) -> bool:
        return self.level is Level.PAD

    def __str__(self) -> str:
        if self.level is Level.PAD:
            return "pad"
        return f"{self.vertex}^{int(self.level)}"


def maintenance(n: int) -> Waypoint:
    """The maintenance waypoint v_n (the paper labels the maintenance site n)."""
    return Waypoint(n, Level.PAD)
