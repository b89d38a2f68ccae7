"""The circulation pairs of a plan of many cells, found without testing all pairs.

Within a cell the pairs come from its symmetry (:mod:`ocu.safety.symmetry`) or, for an edited
cell, from the exhaustive search over that cell's own legs. Across cells, a cell's a1/a2 legs
lie over the convex hull of its vertices in plan view, so two cells whose hulls are farther
apart than the near set's limit have no pair under it: an STRtree of the hulls names the
neighbouring cells, and only their legs are paired. The cost grows with the number of cells,
not with its square.
"""

from __future__ import annotations

import numpy as np
import shapely

from ocu.planning.plan import Plan
from ocu.safety.nearset import IntArray, NearSet
from ocu.safety.search import all_pairs_near
from ocu.safety.segment import PairKernel
from ocu.safety.symmetry import is_symmetric, symmetric_near


def cells_near(plan: Plan, kernel: PairKernel) -> NearSet:
    """Circulation near set of every pair of a1/a2 legs of different drones of ``plan``."""
    own: list[NearSet] = []
    for c in plan.cells:
        rows = plan.cell_legs(c.index)
        if is_symmetric(c):
            own.append(symmetric_near(kernel, c, int(rows[0])))
        else:
            own.append(all_pairs_near(kernel, rows, rows))
    limit = min(ns.limit for ns in own)
    i = [ns.i for ns in own]
    j = [ns.j for ns in own]
    d = [ns.d for ns in own]
    hulls = shapely.convex_hull(shapely.multipoints([c.xy for c in plan.cells]))
    a, b = shapely.STRtree(hulls).query(hulls, predicate="dwithin", distance=limit)
    across = a < b
    a, b = a[across], b[across]
    if a.size:
        ci, cj = _cross_pairs(plan, a, b)
        i.append(ci)
        j.append(cj)
        d.append(kernel.exact(ci, cj)[0])
    return NearSet.of(np.concatenate(i), np.concatenate(j), np.concatenate(d), limit)


def _cross_pairs(plan: Plan, a: IntArray, b: IntArray) -> tuple[IntArray, IntArray]:
    """Every leg of cell ``a[t]`` against every leg of cell ``b[t]``, for each t."""
    rows, cols = [], []
    for ca, cb in zip(a.tolist(), b.tolist(), strict=True):
        la, lb = plan.cell_legs(ca), plan.cell_legs(cb)
        rows.append(np.repeat(la, lb.size))
        cols.append(np.tile(lb, la.size))
    return np.concatenate(rows), np.concatenate(cols)
