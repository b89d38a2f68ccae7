"""A fast lat/lon -> local ENU map for the live monitor, with its error measured, not assumed.

:meth:`LocalFrame.to_enu` asks pymap3d three times per point (tens of microseconds); the
monitor converts every GLOBAL_POSITION_INT of every airborne drone. A first-order
linearisation around the origin is not good enough (its error grows as d²/R: ~16 cm at 1 km),
so this fits a bivariate polynomial (degree 3, raised up to 6 if needed) of (lat, lon) to the
exact map over the plan's area plus a margin, then measures its largest error against
pymap3d on a grid twice as dense as the fit grid (and off its nodes). It is used only if that
error is below :data:`MAX_ERROR_M` (1 cm); points outside the fitted box, or a fit that
fails the bound, go through the exact :meth:`LocalFrame.to_enu`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocu.planning.geodesy import FloatArray, LocalFrame

MAX_ERROR_M = 0.01  #: the largest horizontal error the fast path may have
_FIT_NODES = 25
_CHECK_NODES = 49


def _terms(degree: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]


@dataclass(frozen=True, slots=True)
class Projection:
    """lat, lon (deg), relative altitude -> (east, north, up) metres in a plan's frame."""

    frame: LocalFrame
    lat_c: float
    lon_c: float
    lat_h: float  #: half-height of the fitted box, degrees
    lon_h: float
    terms: tuple[tuple[int, int], ...]
    east: tuple[float, ...]
    north: tuple[float, ...]
    max_error_m: float  #: measured against pymap3d over the box (inf: fast path off)

    @classmethod
    def fit(
        cls, frame: LocalFrame, enu_points: FloatArray, *, margin_m: float = 500.0
    ) -> Projection:
        """Fit over the box of ``enu_points`` (E, N) grown by ``margin_m`` (and 20 %)."""
        pts = np.asarray(enu_points, dtype=float).reshape(-1, 3)
        pts = np.vstack([pts, np.zeros((1, 3))])
        lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
        grow = margin_m + 0.2 * float(np.max(hi - lo))
        corners = np.array([[lo[0] - grow, lo[1] - grow, 0.0], [hi[0] + grow, hi[1] + grow, 0.0]])
        ll = frame.to_geodetic(corners)
        lat_c, lon_c = float(ll[:, 0].mean()), float(ll[:, 1].mean())
        lat_h = float(abs(ll[1, 0] - ll[0, 0])) / 2.0
        lon_h = float(abs(ll[1, 1] - ll[0, 1])) / 2.0
        fit_u = np.linspace(-1.0, 1.0, _FIT_NODES)
        chk_u = np.linspace(-1.0, 1.0, _CHECK_NODES)
        fu, fv = (a.ravel() for a in np.meshgrid(fit_u, fit_u))
        cu, cv = (a.ravel() for a in np.meshgrid(chk_u, chk_u))
        exact_fit = frame.to_enu(lat_c + fu * lat_h, lon_c + fv * lon_h)[:, :2]
        exact_chk = frame.to_enu(lat_c + cu * lat_h, lon_c + cv * lon_h)[:, :2]
        best: Projection | None = None
        for degree in range(3, 7):
            terms = _terms(degree)
            a = np.column_stack([fu**i * fv**j for i, j in terms])
            coef, *_ = np.linalg.lstsq(a, exact_fit, rcond=None)
            b = np.column_stack([cu**i * cv**j for i, j in terms])
            err = float(np.max(np.hypot(*(b @ coef - exact_chk).T)))
            best = cls(
                frame, lat_c, lon_c, lat_h, lon_h, tuple(terms),
                tuple(float(c) for c in coef[:, 0]), tuple(float(c) for c in coef[:, 1]),
                err if err < MAX_ERROR_M else float("inf"),
            )  # fmt: skip
            if err < MAX_ERROR_M:
                break
        assert best is not None
        return best

    @property
    def fast(self) -> bool:
        return self.max_error_m < MAX_ERROR_M

    def to_enu(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """One point, in plain floats: the polynomial inside the box, pymap3d outside."""
        u = (lat - self.lat_c) / self.lat_h
        v = (lon - self.lon_c) / self.lon_h
        if not self.fast or abs(u) > 1.0 or abs(v) > 1.0:
            p = self.frame.to_enu(lat, lon, alt)
            return float(p[0]), float(p[1]), alt
        up = [1.0, u, u * u, u * u * u, u**4, u**5, u**6]
        vp = [1.0, v, v * v, v * v * v, v**4, v**5, v**6]
        e = n = 0.0
        for (i, j), ce, cn in zip(self.terms, self.east, self.north, strict=True):
            t = up[i] * vp[j]
            e += ce * t
            n += cn * t
        return e, n, alt
