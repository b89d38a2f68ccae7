"""The circulant's own structure: rotating every vertex by one step maps the plan onto itself.

With vertices evenly spaced on a circle, rotation by 2*pi/n maps leg a1_j to a1_{j+1}, a2_j to
a2_{j+1}, and the owner of each leg to the next drone (mod k): pairs of different drones go to
pairs of different drones at the same distance. So the distances of all (2n)^2 / 2 leg pairs are
those of two representative rows (a1_0 and a2_0) against the 2n legs, rotated: O(n) work instead
of O(n^2). :func:`is_symmetric` checks the layout really is that regular before this is used.
"""

from __future__ import annotations

import numpy as np

from ocu.planning.cell import Cell
from ocu.safety.nearset import NearSet
from ocu.safety.segment import PairKernel

#: largest vertex deviation from the ideal circle for the symmetric path (metres); the
#: distances it reports then differ from an exhaustive search by at most twice this
SYMMETRY_TOL_M = 2e-10


def is_symmetric(cell: Cell) -> bool:
    """True if the cell's vertices are evenly spaced CCW on its circle (within tolerance)."""
    c = np.asarray(cell.center)
    rel = cell.xy - c
    theta0 = float(np.arctan2(rel[0, 1], rel[0, 0]))
    radius = float(np.hypot(rel[0, 0], rel[0, 1]))
    theta = theta0 + 2.0 * np.pi * np.arange(cell.n) / cell.n
    ideal = np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])
    return bool(np.max(np.abs(rel - ideal)) <= SYMMETRY_TOL_M)


def symmetric_near(kernel: PairKernel, cell: Cell, base: int, *, per_row: int = 6) -> NearSet:
    """Circulation near set of a symmetric cell whose legs start at index ``base``.

    Legs ``base + j`` are a1_j and ``base + n + j`` are a2_j, as :class:`~ocu.planning.plan.Plan`
    lays them out.
    """
    n = cell.n
    legs = np.arange(base, base + 2 * n, dtype=np.int64)
    reps = np.array([base, base + n], dtype=np.int64)
    ri = np.repeat(reps, 2 * n)
    rj = np.tile(legs, 2)
    d, _, _ = kernel.exact(ri, rj)
    d[kernel.owner[ri] == kernel.owner[rj]] = np.inf
    rows = d.reshape(2, 2 * n)
    r = min(per_row, 2 * n - 1)
    kth = np.partition(rows, r - 1, axis=1)[:, r - 1]
    limit = float(kth.min())
    if not np.isfinite(limit):
        limit = float(np.max(rows[np.isfinite(rows)], initial=0.0))
    sel_rep, sel_col = np.nonzero(rows <= limit)
    dist = rows[sel_rep, sel_col]
    # rotate each representative pair to all n positions
    shift = np.arange(n, dtype=np.int64)
    rep_kind = sel_rep  # 0: a1 row, 1: a2 row
    col_kind = sel_col // n
    col_off = sel_col % n
    i = base + rep_kind[:, None] * n + shift[None, :]
    j = base + col_kind[:, None] * n + (col_off[:, None] + shift[None, :]) % n
    dd = np.broadcast_to(dist[:, None], i.shape)
    return NearSet.of(i.ravel(), j.ravel(), dd.ravel().copy(), limit)
