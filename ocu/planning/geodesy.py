"""Geodetic <-> local East-North-Up metres, through pymap3d (WGS-84).

All planning and clearance math runs in one local ENU frame whose origin is the maintenance
site at ground level; altitudes are relative to it (as ArduPilot's relative-altitude frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """A local tangent plane at (lat0, lon0), ground altitude ``alt0`` (m above the ellipsoid)."""

    lat0: float
    lon0: float
    alt0: float = 0.0

    def to_enu(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike = 0.0) -> FloatArray:
        """Geodetic degrees + relative altitude -> array (..., 3) of east, north, up metres."""
        e, n, u = pymap3d.geodetic2enu(
            np.asarray(lat, dtype=float),
            np.asarray(lon, dtype=float),
            np.asarray(alt, dtype=float) + self.alt0,
            self.lat0,
            self.lon0,
            self.alt0,
        )
        return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(np.float64)

    def to_geodetic(self, enu: ArrayLike) -> FloatArray:
        """Array (..., 3) of ENU metres -> array (..., 3) of lat, lon (deg), relative altitude."""
        arr = np.asarray(enu, dtype=float)
        lat, lon, alt = pymap3d.enu2geodetic(
            arr[..., 0], arr[..., 1], arr[..., 2], self.lat0, self.lon0, self.alt0
        )
        return np.stack(np.broadcast_arrays(lat, lon, alt - self.alt0), axis=-1).astype(np.float64)
