"""Flat-earth conversions around a vehicle's local origin (its launch pad).

Each vehicle keeps its own tangent plane centred on its pad, so swarms spread over many
kilometres stay accurate to centimetres over the few kilometres one drone flies.
Local frame: north, east, up (metres). The functions accept floats or numpy arrays.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import numpy.typing as npt

EARTH_RADIUS_M = 6_378_137.0
_DEG = np.pi / 180.0

F = TypeVar("F", float, npt.NDArray[np.float64])


def metres_per_deg_lat() -> float:
    """Metres per degree of latitude on the spherical model."""
    return float(EARTH_RADIUS_M * _DEG)


def metres_per_deg_lon(lat_deg: F) -> F:
    """Metres per degree of longitude at ``lat_deg``."""
    return EARTH_RADIUS_M * _DEG * np.cos(lat_deg * _DEG)  # type: ignore[no-any-return]


def ne_from_latlon(lat0: F, lon0: F, lat: F, lon: F) -> tuple[F, F]:
    """North/east offsets (m) of ``(lat, lon)`` from the origin ``(lat0, lon0)``."""
    north = (lat - lat0) * metres_per_deg_lat()
    east = (lon - lon0) * metres_per_deg_lon(lat0)
    return north, east


def latlon_from_ne(lat0: F, lon0: F, north: F, east: F) -> tuple[F, F]:
    """Latitude/longitude of the point ``north``/``east`` metres from the origin."""
    lat = lat0 + north / metres_per_deg_lat()
    lon = lon0 + east / metres_per_deg_lon(lat0)
    return lat, lon


def offset_latlon(lat: float, lon: float, north: float, east: float) -> tuple[float, float]:
    """Plain-float helper: the point ``north``/``east`` metres from ``(lat, lon)``."""
    la, lo = latlon_from_ne(float(lat), float(lon), float(north), float(east))
    return float(la), float(lo)
