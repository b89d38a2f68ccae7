"""Small-area geodesy for the agent: distances between nearby geodetic points.

Waypoints of one circulant are a few kilometres apart at most, so a local tangent plane at the
pair's mean latitude (equirectangular on the WGS-84 mean radius) is accurate to centimetres.
Altitudes are metres in one vertical frame (relative to home).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_008.8


@dataclass(frozen=True, slots=True)
class Position:
    """Latitude and longitude in degrees, altitude in metres relative to home."""

    lat: float
    lon: float
    alt: float

    def at(self, alt: float) -> Position:
        """The same point at another altitude."""
        return Position(self.lat, self.lon, alt)


def north_east(a: Position, b: Position) -> tuple[float, float]:
    """Metres north and east from ``a`` to ``b``."""
    mean = math.radians((a.lat + b.lat) / 2.0)
    north = math.radians(b.lat - a.lat) * EARTH_RADIUS_M
    east = math.radians(b.lon - a.lon) * EARTH_RADIUS_M * math.cos(mean)
    return north, east


def horizontal_m(a: Position, b: Position) -> float:
    n, e = north_east(a, b)
    return math.hypot(n, e)


def distance_m(a: Position, b: Position) -> float:
    """Straight-line 3-D distance."""
    n, e = north_east(a, b)
    return math.sqrt(n * n + e * e + (b.alt - a.alt) ** 2)


def offset(p: Position, *, north: float, east: float, up: float = 0.0) -> Position:
    """The point ``north``/``east``/``up`` metres from ``p`` (inverse of :func:`north_east`)."""
    lat = p.lat + math.degrees(north / EARTH_RADIUS_M)
    mean = math.radians((p.lat + lat) / 2.0)
    lon = p.lon + math.degrees(east / (EARTH_RADIUS_M * math.cos(mean)))
    return Position(lat, lon, p.alt + up)
