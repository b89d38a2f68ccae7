"""Exact minimum distance between 3-D line segments, vectorised over many pairs.

Ericson, *Real-Time Collision Detection*, 5.1.9 (closest points of two segments), written
branch-free with numpy so one call handles millions of pairs. Robust for parallel segments
(any closest pair is returned) and for degenerate segments (points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

_EPS = 1e-18  # squared length below which a segment is treated as a point (m^2)
_ALL = slice(None)


def segment_distance(
    p0: FloatArray, p1: FloatArray, q0: FloatArray, q1: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Minimum distance between segments ``p0p1`` and ``q0q1`` (arrays of shape (..., 3)).

    Returns ``(distance, s, t)``: the closest points are ``p0 + s (p1 - p0)`` and
    ``q0 + t (q1 - q0)`` with ``s, t`` in [0, 1]. Broadcasting follows numpy rules.
    """
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    s, t = closest_params(a, b, c, e, f)
    diff = r + s[..., None] * d1 - t[..., None] * d2
    dist = np.sqrt(np.einsum("...i,...i->...", diff, diff))
    return dist, s, t


def closest_params(
    a: FloatArray, b: FloatArray, c: FloatArray, e: FloatArray, f: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Parameters (s, t) of the closest points from the dot products ``a = d1.d1``,
    ``b = d1.d2``, ``c = d1.r``, ``e = d2.d2``, ``f = d2.r`` (``r = p0 - q0``).

    Ericson's clamping sequence written without branches: the clamped interior ``s``, then
    the best ``t`` for it, then the best ``s`` for that ``t``. Each step can only lower the
    distance and Ericson's case analysis shows the result is the minimum. For (near-)parallel
    segments the first ``s`` is arbitrary in [0, 1], which is still right; for a point segment
    its parameter is arbitrary and irrelevant (its direction is zero), so the safe divisions
    below need no special case.
    """
    denom = np.maximum(a * e - b * b, 1e-300)
    s = np.clip((b * f - c * e) / denom, 0.0, 1.0)
    t = np.clip((b * s + f) / np.maximum(e, _EPS), 0.0, 1.0)
    s = np.clip((b * t - c) / np.maximum(a, _EPS), 0.0, 1.0)
    return s, t


@dataclass(frozen=True, slots=True)
class Rows:
    """Per-leg terms of a block of row legs (relative to a kernel's origin)."""

    p0: FloatArray
    d: FloatArray
    a: FloatArray
    p0d: FloatArray
    pp: FloatArray
    lo: FloatArray
    hi: FloatArray
    owner: NDArray[np.int64]


class PairKernel:
    """Fast distances between many legs of one set, a block of rows against columns at a time.

    Dot products come from small matrix products over per-leg terms precomputed once. The
    squared distance is the least of five candidates, each an actual pair of points on the two
    segments: the four end-point-to-segment distances and the interior stationary point with its
    parameters clamped into [0, 1]. The true minimum is always one of them, so no branch is
    needed; clamping keeps the parallel case finite. The expansion loses a little precision
    (about 1e-8 m^2 at kilometre coordinates), so :meth:`exact` recomputes the pairs whose
    figures are reported. Segments must have positive length (the plan drops point legs).
    """

    __slots__ = (
        "_a",
        "_d",
        "_dT",
        "_hiT",
        "_loT",
        "_owner",
        "_p0",
        "_p0T",
        "_p0d",
        "_p1",
        "_pp",
        "origin",
        "tol_sq",
    )

    def __init__(self, p0: FloatArray, p1: FloatArray, owner: NDArray[np.int64]) -> None:
        # Work relative to the centroid: smaller coordinates, smaller rounding in the expansion.
        self.origin = np.mean(p0, axis=0) if len(p0) else np.zeros(3)
        self._p0 = np.ascontiguousarray(p0 - self.origin, dtype=np.float64)
        self._p1 = np.ascontiguousarray(p1 - self.origin, dtype=np.float64)
        scale = float(np.max(np.abs(np.concatenate([self._p0, self._p1])), initial=1.0))
        #: bound on the rounding error of :meth:`squared` (m^2), with a wide safety factor
        self.tol_sq = 1e-14 * (scale + 1.0) ** 2  # measured worst: 2e-15 * scale^2
        self._d = self._p1 - self._p0
        self._p0T = np.ascontiguousarray(self._p0.T)
        self._dT = np.ascontiguousarray(self._d.T)
        self._a = np.einsum("ij,ij->i", self._d, self._d)
        if self._a.size and float(self._a.min()) <= _EPS:
            raise ValueError("PairKernel needs segments of positive length")
        self._p0d = np.einsum("ij,ij->i", self._p0, self._d)
        self._pp = np.einsum("ij,ij->i", self._p0, self._p0)
        self._loT = np.ascontiguousarray(np.minimum(self._p0, self._p1).T)
        self._hiT = np.ascontiguousarray(np.maximum(self._p0, self._p1).T)
        self._owner = np.asarray(owner, dtype=np.int64)

    def rows_of(self, p0: FloatArray, p1: FloatArray, owner: NDArray[np.int64]) -> Rows:
        """Row terms for arbitrary segments (e.g. moved legs) against this kernel's columns."""
        q0 = np.ascontiguousarray(p0 - self.origin)
        d = np.ascontiguousarray(p1 - p0)
        return Rows(
            p0=q0,
            d=d,
            a=np.einsum("ij,ij->i", d, d),
            p0d=np.einsum("ij,ij->i", q0, d),
            pp=np.einsum("ij,ij->i", q0, q0),
            lo=np.minimum(q0, q0 + d),
            hi=np.maximum(q0, q0 + d),
            owner=np.asarray(owner, dtype=np.int64),
        )

    def rows(self, idx: NDArray[np.int64]) -> Rows:
        """Row terms of this kernel's own legs ``idx``."""
        return Rows(
            p0=self._p0[idx],
            d=self._d[idx],
            a=self._a[idx],
            p0d=self._p0d[idx],
            pp=self._pp[idx],
            lo=self._loT[:, idx].T,
            hi=self._hiT[:, idx].T,
            owner=self._owner[idx],
        )

    def box_hits(
        self, rows: Rows, cols: slice, limit: float, *, axes: int = 3
    ) -> tuple[NDArray[np.intp], ...]:
        """Positions (row, column - cols.start) of pairs of different owners whose bounding
        boxes are within ``limit``: a cheap, conservative filter (box distance never exceeds
        the segment distance). ``axes=2`` compares plan-view boxes only (cheaper, as safe)."""
        d2: FloatArray | None = None
        for ax in range(axes):
            lo_c, hi_c = self._loT[ax, cols], self._hiT[ax, cols]
            gap = lo_c[None, :] - rows.hi[:, ax, None]
            np.maximum(gap, rows.lo[:, ax, None] - hi_c[None, :], out=gap)
            np.maximum(gap, 0.0, out=gap)
            gap *= gap
            if d2 is None:
                d2 = gap
            else:
                d2 += gap
        assert d2 is not None
        hit = d2 <= limit * limit
        hit &= rows.owner[:, None] != self._owner[cols][None, :]
        return tuple(np.nonzero(hit))

    def squared(
        self,
        rows: NDArray[np.int64] | Rows,
        cols: NDArray[np.int64] | slice = _ALL,
        *,
        mask_owner: bool = True,
    ) -> FloatArray:
        """Squared distances, shape (len(rows), len(cols)); pairs of one owner are +inf.

        ``rows`` are leg indices or :class:`Rows` terms; ``cols`` a slice (a view, no copy:
        the fast path) or an index array.
        """
        r = rows if isinstance(rows, Rows) else self.rows(rows)
        p0cT, dcT = self._p0T[:, cols], self._dT[:, cols]
        a_c, p0d_c, pp_c, own_c = (
            self._a[cols],
            self._p0d[cols],
            self._pp[cols],
            self._owner[cols],
        )
        b = r.d @ dcT
        c = r.d @ p0cT
        np.subtract(r.p0d[:, None], c, out=c)
        f = r.p0 @ dcT
        f -= p0d_c[None, :]
        rr = r.p0 @ p0cT
        rr *= -2.0
        rr += r.pp[:, None]
        rr += pp_c[None, :]
        d2 = _projected_min(r.a[:, None], b, c, a_c[None, :], f)
        d2 += rr
        np.maximum(d2, 0.0, out=d2)
        if mask_owner:  # else the caller drops same-owner pairs from the few it keeps
            d2[r.owner[:, None] == own_c[None, :]] = np.inf
        return d2

    def with_legs(self, idx: NDArray[np.int64], p0: FloatArray, p1: FloatArray) -> PairKernel:
        """A kernel with legs ``idx`` moved (same origin): O(L) copies, O(len(idx)) maths."""
        new = object.__new__(PairKernel)
        new.origin = self.origin
        new.tol_sq = self.tol_sq
        new._owner = self._owner
        new._p0 = self._p0.copy()
        new._p1 = self._p1.copy()
        new._p0[idx] = p0 - self.origin
        new._p1[idx] = p1 - self.origin
        new._d = self._d.copy()
        new._d[idx] = new._p1[idx] - new._p0[idx]
        new._p0T = self._p0T.copy()
        new._p0T[:, idx] = new._p0[idx].T
        new._dT = self._dT.copy()
        new._dT[:, idx] = new._d[idx].T
        new._a = self._a.copy()
        new._a[idx] = np.einsum("ij,ij->i", new._d[idx], new._d[idx])
        if float(new._a[idx].min(initial=1.0)) <= _EPS:
            raise ValueError("PairKernel needs segments of positive length")
        new._p0d = self._p0d.copy()
        new._p0d[idx] = np.einsum("ij,ij->i", new._p0[idx], new._d[idx])
        new._pp = self._pp.copy()
        new._pp[idx] = np.einsum("ij,ij->i", new._p0[idx], new._p0[idx])
        new._loT = self._loT.copy()
        new._loT[:, idx] = np.minimum(new._p0[idx], new._p1[idx]).T
        new._hiT = self._hiT.copy()
        new._hiT[:, idx] = np.maximum(new._p0[idx], new._p1[idx]).T
        return new

    def exact(
        self, i: NDArray[np.int64], j: NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Exact distances (and closest-point parameters) of the pairs ``(i[m], j[m])``."""
        return segment_distance(self._p0[i], self._p1[i], self._p0[j], self._p1[j])

    @property
    def owner(self) -> NDArray[np.int64]:
        return self._owner

    def __len__(self) -> int:
        return int(self._p0.shape[0])


def _projected_min(
    a: FloatArray, b: FloatArray, c: FloatArray, e: FloatArray, f: FloatArray
) -> FloatArray:
    """``|r + s d1 - t d2|^2 - |r|^2`` at the closest parameters, branch-free.

    ``a = d1.d1`` (R, 1), ``e = d2.d2`` (1, C), ``b = d1.d2``, ``c = d1.r``, ``f = d2.r`` (R, C)
    with ``r = p0 - q0``. Ericson's clamping sequence written without branches: the clamped
    interior ``s``, then the best ``t`` for it, then the best ``s`` for that ``t`` (each step
    can only lower the distance, and Ericson's case analysis shows the result is the minimum).
    For (near-)parallel segments the first ``s`` is arbitrary in [0, 1], which is still right.
    In-place arithmetic only: this is the hot loop of the certificate.
    """
    denom = a * e
    denom -= b * b
    np.maximum(denom, 1e-300, out=denom)
    s = b * f
    tmp = c * e
    s -= tmp
    s /= denom
    np.clip(s, 0.0, 1.0, out=s)
    t = b * s
    t += f
    t /= e
    np.clip(t, 0.0, 1.0, out=t)
    np.multiply(b, t, out=s)
    s -= c
    s /= a
    np.clip(s, 0.0, 1.0, out=s)
    # s (s a + 2 c) + t (t e - 2 f) - 2 s t b
    np.multiply(s, a, out=tmp)
    tmp += c
    tmp += c
    tmp *= s
    np.multiply(t, e, out=denom)
    denom -= f
    denom -= f
    denom *= t
    tmp += denom
    s *= t
    s *= b
    tmp -= s
    tmp -= s
    return tmp
