"""Geodetic <-> local East-North-Up metres, through pymap3d (WGS-84).

All planning and clearance math runs in one local frame whose origin is the maintenance site.
Horizontal positions are the site's tangent-plane East/North metres (pymap3d, WGS-84); the
third axis is the altitude relative to home, as ArduPilot's relative-altitude frame flies it.
So a waypoint at (x, y, z) is flown at the lat/lon of the plane point (x, y) — the ground point
on its ellipsoid normal — and z metres above home, whatever the curvature drop of the tangent
plane there (about 8 m at 10 km).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """A local frame at (lat0, lon0); ``alt0`` is the site's height above the ellipsoid."""

    lat0: float
    lon0: float
    alt0: float = 0.0

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike = 0.0) -> FloatArray:
        """Lat, lon (degrees) + altitude relative to home -> array (..., 3) of east, north, up.

        East/north are those of the tangent-plane point whose lat/lon is (lat, lon): found by
        asking pymap3d for the height that puts (lat, lon) on the plane (two Newton steps,
        exact to well below a micrometre at tens of kilometres).
        """
        if isinstance(lat, float | int) and isinstance(lon, float | int):
            return self._point_to_enu(float(lat), float(lon), alt)
        lat_a = np.asarray(lat, dtype=float)
        lon_a = np.asarray(lon, dtype=float)
        h = np.full(np.broadcast(lat_a, lon_a).shape, self.alt0)
        for _ in range(3):
            e, n, u = pymap3d.geodetic2enu(lat_a, lon_a, h, self.lat0, self.lon0, self.alt0)
            h = h - u
        up = np.asarray(alt, dtype=float)
        return np.stack(np.broadcast_arrays(e, n, up), axis=-1).astype(np.float64)

    def _point_to_enu(self, lat: float, lon: float, alt: ArrayLike) -> FloatArray:
        """:meth:`to_enu` of one point in plain floats (the edit path: 3x faster)."""
        h = self.alt0
        e = n = 0.0
        for _ in range(3):
            e, n, u = pymap3d.geodetic2enu(lat, lon, h, self.lat0, self.lon0, self.alt0)
            h -= float(u)
        return np.array([float(e), float(n), float(np.asarray(alt, dtype=float))])

    def to_geodetic(self, enu: ArrayLike) -> FloatArray:
        """Array (..., 3) of east, north, up -> (..., 3) of the lat, lon (degrees) of the
        tangent-plane point (east, north) and the altitude relative to home."""
        arr = np.asarray(enu, dtype=float)
        lat, lon, _ = pymap3d.enu2geodetic(
            arr[..., 0], arr[..., 1], np.zeros(arr.shape[:-1]), self.lat0, self.lon0, self.alt0
        )
        return np.stack(np.broadcast_arrays(lat, lon, arr[..., 2]), axis=-1).astype(np.float64)
