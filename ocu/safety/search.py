"""Building near sets from scratch: blocked all-pairs, and a plan-view index for short legs.

* :func:`all_pairs_near` — every row against every column in blocks with :class:`PairKernel`;
  keeps each row's ``r`` closest partners, so the limit is the smallest r-th-neighbour distance
  over all rows and the set holds every pair under it. General: any geometry.
* :func:`radius_near` — for classes whose row legs are short (launch/landing legs): a shapely
  STRtree over plan-view footprints finds candidates within a radius (a plan-view distance never
  exceeds the 3-D one, so nothing is missed); the radius doubles until a pair is found.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from ocu.safety.nearset import FloatArray, IntArray, NearSet
from ocu.safety.segment import PairKernel

_BLOCK = 16  # rows per block: keeps the temporaries in cache (measured fastest on 2 cores)


def _exact_pairs(kernel: PairKernel, i: IntArray, j: IntArray) -> FloatArray:
    if i.size == 0:
        return np.zeros(0)
    d, _, _ = kernel.exact(i, j)
    return d


def all_pairs_near(
    kernel: PairKernel, rows: IntArray, cols: IntArray, *, per_row: int = 6
) -> NearSet:
    """Near set of the pairs rows x cols by exhaustive blocked search (see module doc).

    If rounding leaves the set empty (distances below ~1e-4 m), the search widens ``per_row``.
    """
    if rows.size == 0 or cols.size == 0:
        return NearSet.empty(np.inf)
    while True:
        near = _all_pairs_once(kernel, rows, cols, per_row)
        if len(near) or per_row >= cols.size:
            return near
        per_row *= 4


def _all_pairs_once(kernel: PairKernel, rows: IntArray, cols: IntArray, per_row: int) -> NearSet:
    r = min(per_row, cols.size)
    cand_i: list[IntArray] = []
    cand_j: list[IntArray] = []
    cand_d2: list[FloatArray] = []
    kth = np.inf
    for start in range(0, rows.size, _BLOCK):
        block = rows[start : start + _BLOCK]
        d2 = kernel.squared(block, cols)
        part = np.argpartition(d2, r - 1, axis=1)[:, :r]
        vals = np.take_along_axis(d2, part, axis=1)
        kth = min(kth, float(vals.max(axis=1).min()))
        cand_i.append(np.repeat(block, r))
        cand_j.append(cols[part.ravel()])
        cand_d2.append(vals.ravel())
    i = np.concatenate(cand_i)
    j = np.concatenate(cand_j)
    d2 = np.concatenate(cand_d2)
    if not np.isfinite(kth):
        # every row has fewer than r partners of another drone: the candidates are complete
        finite = np.isfinite(d2)
        limit = np.inf
    else:
        # a pair whose exact distance is under `limit` had approximate d^2 under every
        # row's r-th value, so it is among its row's candidates
        limit = float(np.sqrt(max(kth - kernel.tol_sq, 0.0)))
        finite = d2 <= (limit**2 + kernel.tol_sq)
    i, j = i[finite], j[finite]
    return NearSet.of(i, j, _exact_pairs(kernel, i, j), limit)


def footprints(p0: FloatArray, p1: FloatArray) -> NDArray[np.object_]:
    """Plan-view shapely geometries of segments (points for vertical legs)."""
    xy = np.stack([p0[:, :2], p1[:, :2]], axis=1)
    lines: NDArray[np.object_] = np.asarray(shapely.linestrings(xy), dtype=object)
    vertical = np.linalg.norm(p1[:, :2] - p0[:, :2], axis=-1) < 1e-9
    if vertical.any():
        lines[vertical] = shapely.points(p0[vertical, :2])
    return lines


def radius_near(
    kernel: PairKernel,
    p0: FloatArray,
    p1: FloatArray,
    rows: IntArray,
    cols: IntArray,
    *,
    start_radius: float,
    max_radius: float,
) -> NearSet:
    """Near set of rows x cols holding every pair within a radius, found with an STRtree."""
    if rows.size == 0 or cols.size == 0:
        return NearSet.empty(np.inf)
    geoms = footprints(p0, p1)
    tree = shapely.STRtree(geoms[cols])
    radius = max(start_radius, 1e-3)
    owner = kernel.owner
    while True:
        hit = tree.query(geoms[rows], predicate="dwithin", distance=radius)
        i = rows[hit[0]]
        j = cols[hit[1]]
        keep = (owner[i] != owner[j]) & (i != j)
        i, j = i[keep], j[keep]
        d = _exact_pairs(kernel, i, j)
        near = NearSet.of(i, j, d, radius)
        if len(near) or radius >= max_radius:
            return near if len(near) else NearSet.empty(radius)
        radius *= 2.0
