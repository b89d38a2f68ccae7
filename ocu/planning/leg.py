"""Legs: the straight 3-D segments drones fly, each owned by exactly one drone.

A circulant cell of n vertices has n a1 legs (``j^1 -> (j+1)^2``, climbing) and n a2 legs
(``j^2 -> (j+k-1)^1``, descending). Every drone also has an access path between its pad and its
first low waypoint, flown up at launch and down at landing: a vertical TAKEOFF leg above the pad
and a level TRANSIT leg at altitude L. A :class:`LegSet` holds all legs of a plan as arrays.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class LegKind(enum.IntEnum):
    A1 = 0  #: j^1 -> (j+1)^2, climbing from L to H
    A2 = 1  #: j^2 -> (j+k-1)^1, descending from H to L
    TAKEOFF = 2  #: pad (Z) -> above the pad at L (and back down at landing)
    TRANSIT = 3  #: above the pad at L -> first low waypoint i^1 (and back at landing)

    @property
    def is_access(self) -> bool:
        return self in (LegKind.TAKEOFF, LegKind.TRANSIT)


@dataclass(frozen=True, slots=True)
class LegSet:
    """All legs of a plan as parallel arrays (length L each; points are ENU metres).

    ``owner`` is the global drone index (cell's first drone + swarm ID), ``vertex`` the vertex
    the leg starts from (for access legs: the drone's first vertex), ``cell`` its cell.
    """

    p0: FloatArray  #: (L, 3) start points
    p1: FloatArray  #: (L, 3) end points
    kind: IntArray  #: LegKind values
    owner: IntArray
    cell: IntArray
    vertex: IntArray  #: tail vertex (access legs: the drone's first vertex)
    head: IntArray  #: head vertex
    n_circulation: int = field(init=False, repr=False)  #: a1/a2 legs (they come first)

    def __post_init__(self) -> None:
        first = int(np.searchsorted(self.kind, int(LegKind.TAKEOFF), side="left"))
        object.__setattr__(self, "n_circulation", first)

    def __len__(self) -> int:
        return int(self.p0.shape[0])

    @property
    def circulation(self) -> slice:
        """The a1/a2 legs: they come first, every cell's in turn."""
        return slice(0, self.circulation_count)

    @property
    def access(self) -> slice:
        """The takeoff/transit legs: they follow the circulation legs."""
        return slice(self.circulation_count, len(self))

    @property
    def circulation_count(self) -> int:
        """a1/a2 legs come first: the index of the first access leg."""
        return self.n_circulation

    def indices(self, part: slice) -> IntArray:
        return np.arange(part.start, part.stop, dtype=np.int64)

    def length(self) -> FloatArray:
        return np.asarray(np.linalg.norm(self.p1 - self.p0, axis=-1), dtype=np.float64)

    def describe(self, i: int) -> str:
        """Human words for leg ``i``, e.g. ``"a2 4^2->6^1 (drone 0)"``; in a plan of many
        cells the cell too: ``"a2 4^2->6^1 of cell 3 (drone 12)"``."""
        kind = LegKind(int(self.kind[i]))
        owner = int(self.owner[i])
        v = int(self.vertex[i])
        cell = f" of cell {int(self.cell[i])}" if int(self.cell.max(initial=0)) > 0 else ""
        if kind is LegKind.TAKEOFF:
            return f"takeoff at pad {owner} (drone {owner})"
        if kind is LegKind.TRANSIT:
            return f"transit pad {owner}->{v}^1{cell} (drone {owner})"
        return f"{kind.name.lower()} {self.label(i)}{cell} (drone {owner})"

    def label(self, i: int) -> str:
        """``"3^1->4^2"`` for an a1 leg, ``"4^2->6^1"`` for an a2 leg."""
        tail, head = int(self.vertex[i]), int(self.head[i])
        if int(self.kind[i]) == LegKind.A1:
            return f"{tail}^1->{head}^2"
        if int(self.kind[i]) == LegKind.A2:
            return f"{tail}^2->{head}^1"
        return f"pad->{head}^1"

    def with_points(self, idx: IntArray, p0: FloatArray, p1: FloatArray) -> LegSet:
        """A copy with legs ``idx`` moved to new end points (the edit check uses this)."""
        np0 = self.p0.copy()
        np1 = self.p1.copy()
        np0[idx] = p0
        np1[idx] = p1
        return LegSet(np0, np1, self.kind, self.owner, self.cell, self.vertex, self.head)
