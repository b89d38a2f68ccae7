"""Near sets: every leg pair of one class that is closer than a limit, with exact distances.

The certificate keeps, per pair class, *all* pairs whose distance is at most ``limit``. Its
minimum is then the class minimum whenever the set is non-empty, and an edit only has to
recompute the pairs that touch the moved legs: drop the old ones, add the new ones that fall
under the limit. The invariant survives every edit; an emptied set is rebuilt from scratch.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


class PairClass(enum.Enum):
    """Which legs a pair joins; each class keeps its own near set and figure."""

    CIRCULATION = "circulation"  #: a1/a2 leg against a1/a2 leg (the circulant itself)
    ACCESS = "access"  #: a launch/landing leg against an a1/a2 leg
    PADS = "pads"  #: launch/landing leg against launch/landing leg


@dataclass(frozen=True, slots=True)
class NearSet:
    """All pairs (i < j) of one class with exact distance ``d <= limit``."""

    i: IntArray
    j: IntArray
    d: FloatArray
    limit: float

    @staticmethod
    def empty(limit: float) -> NearSet:
        return NearSet(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), limit)

    @staticmethod
    def of(
        i: IntArray, j: IntArray, d: FloatArray, limit: float, *, unique: bool = False
    ) -> NearSet:
        """Canonical (i < j, d <= limit) near set from raw pairs; ``unique`` if none repeats."""
        lo = np.minimum(i, j)
        hi = np.maximum(i, j)
        keep = d <= limit
        lo, hi, d = lo[keep], hi[keep], d[keep]
        if lo.size and not unique:
            key = lo * (int(hi.max()) + 1) + hi
            _, first = np.unique(key, return_index=True)
            lo, hi, d = lo[first], hi[first], d[first]
        return NearSet(lo.astype(np.int64), hi.astype(np.int64), d.astype(np.float64), limit)

    def __len__(self) -> int:
        return int(self.d.size)

    def argmin(self) -> int | None:
        """Position of the closest pair, or None if the set is empty."""
        return int(np.argmin(self.d)) if self.d.size else None

    def smallest(self, count: int) -> IntArray:
        """Positions of the ``count`` closest pairs, closest first."""
        if count == 1 and self.d.size:
            return np.array([int(np.argmin(self.d))], dtype=np.int64)
        if self.d.size <= count:
            return np.argsort(self.d, kind="stable").astype(np.int64)
        part = np.argpartition(self.d, count - 1)[:count]
        return part[np.argsort(self.d[part], kind="stable")].astype(np.int64)

    def replaced(self, changed: BoolArray, i: IntArray, j: IntArray, d: FloatArray) -> NearSet:
        """Drop every pair touching a changed leg; add the new pairs ``(i, j, d)`` under limit.

        ``i`` are changed legs; a pair of two changed legs may come in both orders.
        """
        keep = ~(changed[self.i] | changed[self.j])
        once = ~changed[j] | (i < j)
        fresh = NearSet.of(i[once], j[once], d[once], self.limit, unique=True)
        return NearSet(
            np.concatenate([self.i[keep], fresh.i]),
            np.concatenate([self.j[keep], fresh.j]),
            np.concatenate([self.d[keep], fresh.d]),
            self.limit,
        )
