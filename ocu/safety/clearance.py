"""The clearance certificate: the minimum 3-D distance between legs flown by different drones.

The paper proves legs never *intersect*; that is no safety margin. A plan is accepted only if
every pair of legs of different drones — a1, a2, launch and landing legs — stays at least
``separation + 2 x corridor`` apart. The certificate says the figure, which pair attains it and
where, per pair class (circulation, access, pads).

Building it does not test all pairs when it need not: a symmetric cell is certified from two
representative rows (:mod:`ocu.safety.symmetry`), short launch/landing legs through a plan-view
index, anything else by blocked exhaustive search (:mod:`ocu.safety.search`). Edits update it
incrementally (:meth:`Clearance.moved`) with the same result as a rebuild.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ocu.planning.geodesy import LocalFrame
from ocu.planning.leg import LegKind, LegSet
from ocu.planning.plan import Plan
from ocu.safety.cells import cells_near
from ocu.safety.convexity import convexity_problem
from ocu.safety.nearset import BoolArray, FloatArray, IntArray, NearSet, PairClass
from ocu.safety.search import all_pairs_near, radius_near
from ocu.safety.segment import PairKernel, Rows, segment_distance
from ocu.safety.symmetry import is_symmetric, symmetric_near


@dataclass(frozen=True)
class ClosestPair:
    """A pair of legs of different drones: its exact distance, and (computed when first asked
    for) the legs in words, the closest points and where they are."""

    leg_a: int
    leg_b: int
    distance_m: float
    pair_class: PairClass
    legs: LegSet = field(repr=False, compare=False)
    frame: LocalFrame = field(repr=False, compare=False)

    @cached_property
    def leg_a_text(self) -> str:
        return self.legs.describe(self.leg_a)

    @cached_property
    def leg_b_text(self) -> str:
        return self.legs.describe(self.leg_b)

    @cached_property
    def _points(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        lg, a, b = self.legs, self.leg_a, self.leg_b
        _, s, t = segment_distance(lg.p0[a], lg.p1[a], lg.p0[b], lg.p1[b])
        pa = lg.p0[a] + float(s) * (lg.p1[a] - lg.p0[a])
        pb = lg.p0[b] + float(t) * (lg.p1[b] - lg.p0[b])
        return _t3(pa), _t3(pb)

    @property
    def point_a(self) -> tuple[float, float, float]:
        """Closest point on leg a (ENU metres)."""
        return self._points[0]

    @property
    def point_b(self) -> tuple[float, float, float]:
        return self._points[1]

    @cached_property
    def where(self) -> tuple[float, float, float]:
        """Lat, lon, relative altitude of the midpoint."""
        mid = (np.asarray(self.point_a) + np.asarray(self.point_b)) / 2.0
        return _t3(self.frame.to_geodetic(mid))


@dataclass(frozen=True, slots=True)
class ClearanceReport:
    """The figures of a certificate, in the words the operator reads."""

    requirement_m: float
    separation_m: float
    corridor_m: float
    min_m: float
    circulation_min_m: float
    access_min_m: float
    pads_min_m: float
    pads_time_divided: bool
    closest: ClosestPair | None
    worst_pairs: tuple[ClosestPair, ...]
    method: str
    ok: bool

    def _closest_in(self, classes: set[PairClass]) -> ClosestPair | None:
        return next((p for p in self.worst_pairs if p.pair_class in classes), None)

    def verdict(self) -> str:
        """One plain sentence: PASS/FAIL, the figure, the pair and what to do."""
        req = (
            f"{self.requirement_m:.2f} m (separation {self.separation_m:g} m + 2 x corridor "
            f"{self.corridor_m:g} m)"
        )
        space = {PairClass.CIRCULATION, PairClass.ACCESS}
        if not self.pads_time_divided:
            space.add(PairClass.PADS)
        figures = {
            PairClass.CIRCULATION: self.circulation_min_m,
            PairClass.ACCESS: self.access_min_m,
            PairClass.PADS: self.pads_min_m,
        }
        worst_class = min(space, key=lambda pc: figures[pc])
        figure = figures[worst_class]
        c = self._closest_in({worst_class})
        pair = f" between {c.leg_a_text} and {c.leg_b_text}" if c else ""
        if self.ok:
            extra = ""
            if self.pads_time_divided and self.pads_min_m < self.requirement_m:
                extra = (
                    f"; launch/landing legs come within {self.pads_min_m:.2f} m of each other"
                    " and rely on the time-division launch schedule"
                )
            return f"PASS: minimum clearance {figure:.2f} m{pair} meets {req}{extra}."
        fix = {
            PairClass.CIRCULATION: "Raise H - L, enlarge the radius, choose another n, or fly "
            "fewer drones per cell (`ocu plan --advise` shows what works).",
            PairClass.ACCESS: "Move the pads (pads.offset_m) or the maintenance site so launch "
            "and landing legs stay clear of the circulation.",
            PairClass.PADS: "Space the pads further apart (a larger pads.offset_m or radius), or "
            "use pads.layout = 'site' with the time-division launch schedule.",
        }[worst_class]
        return f"FAIL: minimum clearance {figure:.3f} m{pair} is below {req}. {fix}"


def _circulation_columns(
    plan: Plan, legs: LegSet, changed: IntArray, limit: float
) -> slice | IntArray:
    """The a1/a2 legs an edit's moved legs are paired with: all of them in one cell; in a plan
    of many cells, those of the moved cells and of every cell whose disc comes within
    ``limit`` of theirs (the others cannot enter the near set)."""
    if len(plan.cells) == 1:
        return legs.circulation
    moved = np.unique(legs.cell[changed])
    near = np.unique(np.concatenate([plan.cells_near(int(c), limit) for c in moved]))
    return np.concatenate([plan.cell_legs(int(c)) for c in near])


class _LazyKernel:
    """The kernel of an edited plan, made from its parent's only when first needed.

    An edit check computes with the parent's kernel plus the moved legs' own terms, so a
    verdict costs no O(L) copy; the copy is paid once, by the next edit made from this plan.
    """

    __slots__ = ("_base", "_idx", "_kernel", "_p0", "_p1")

    def __init__(self, base: PairKernel, idx: IntArray, p0: FloatArray, p1: FloatArray) -> None:
        self._base, self._idx, self._p0, self._p1 = base, idx, p0, p1
        self._kernel: PairKernel | None = None

    def get(self) -> PairKernel:
        if self._kernel is None:
            self._kernel = self._base.with_legs(self._idx, self._p0, self._p1)
        return self._kernel


@dataclass(frozen=True)
class Clearance:
    """A certificate for one plan: per-class near sets over the plan's legs."""

    plan: Plan
    near: dict[PairClass, NearSet]
    method: str
    _legs: LegSet = field(repr=False)
    _kernel: PairKernel | _LazyKernel = field(repr=False)

    @cached_property
    def convexity(self) -> tuple[str | None, ...]:
        """Per cell, None if its polygon is strictly convex, else what is wrong (rule 1)."""
        return tuple(convexity_problem(c.xy) for c in self.plan.cells)

    @property
    def kernel(self) -> PairKernel:
        k = self._kernel
        return k.get() if isinstance(k, _LazyKernel) else k

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def build(cls, plan: Plan) -> Clearance:
        legs = plan.legs
        kernel = PairKernel(legs.p0, legs.p1, legs.owner)
        near = {pc: cls._build_class(plan, kernel, legs, pc) for pc in PairClass}
        if len(plan.cells) > 1:
            method = "cells"
        else:
            method = "symmetric" if is_symmetric(plan.cells[0]) else "all-pairs"
        return cls(plan=plan, near=near, method=method, _legs=legs, _kernel=kernel)

    @staticmethod
    def _build_class(plan: Plan, kernel: PairKernel, legs: LegSet, pc: PairClass) -> NearSet:
        circ, acc = legs.indices(legs.circulation), legs.indices(legs.access)
        if pc is PairClass.CIRCULATION:
            if len(plan.cells) > 1:
                return cells_near(plan, kernel)
            if is_symmetric(plan.cells[0]):
                return symmetric_near(kernel, plan.cells[0], 0)
            return all_pairs_near(kernel, circ, circ)
        span = float(np.ptp(np.concatenate([legs.p0, legs.p1])[:, :2], axis=0).max()) + 1.0
        cols = circ if pc is PairClass.ACCESS else acc
        return radius_near(
            kernel,
            legs.p0,
            legs.p1,
            acc,
            cols,
            start_radius=plan.requirement_m,
            max_radius=4.0 * span,
        )

    # -- edits -------------------------------------------------------------------------------
    def moved(self, new_plan: Plan, changed: IntArray) -> Clearance:
        """The certificate of ``new_plan``, which differs from this plan in legs ``changed``.

        Recomputes only the pairs that touch a changed leg; every near set keeps its invariant,
        so the figures equal those of :meth:`build` on ``new_plan``. The moved legs' new terms
        are computed against this plan's kernel, and the few columns that moved are patched.
        Circulation pairs go through the dense kernel (long chords defeat any box filter);
        pairs with a short launch/landing leg are first filtered by bounding boxes.
        """
        legs = new_plan.legs
        base = self.kernel
        mask: BoolArray = np.zeros(len(legs), dtype=bool)
        mask[changed] = True
        is_acc = legs.kind[changed] >= int(LegKind.TAKEOFF)
        rows_c, rows_a = changed[~is_acc], changed[is_acc]
        circ, acc = legs.circulation, legs.access
        lim = {pc: ns.limit for pc, ns in self.near.items()}
        new_c = base.rows_of(legs.p0[rows_c], legs.p1[rows_c], legs.owner[rows_c])
        new_a = (
            base.rows_of(legs.p0[rows_a], legs.p1[rows_a], legs.owner[rows_a])
            if rows_a.size
            else new_c
        )
        # circulation: moved a1/a2 legs against every a1/a2 leg (moved columns patched below)
        # that may come within the limit: of every cell, or of the cells near the moved one
        cols_c = _circulation_columns(new_plan, legs, changed, lim[PairClass.CIRCULATION])
        d2 = base.squared(new_c, cols_c, mask_owner=False)
        ri, ci = np.nonzero(d2 <= lim[PairClass.CIRCULATION] ** 2 + base.tol_sq)
        cj = ci + circ.start if isinstance(cols_c, slice) else cols_c[ci]
        other = legs.owner[rows_c[ri]] != legs.owner[cj]
        cand = {PairClass.CIRCULATION: [(rows_c[ri[other]], cj[other])]}
        # access and pads: bounding boxes first
        cand[PairClass.ACCESS] = [
            self._hits(base, new_c, rows_c, acc, lim[PairClass.ACCESS]),
            self._hits(base, new_a, rows_a, circ, lim[PairClass.ACCESS]),
        ]
        cand[PairClass.PADS] = [self._hits(base, new_a, rows_a, acc, lim[PairClass.PADS])]
        # pairs of two moved legs: the columns above used their old positions
        both_i = np.repeat(changed, changed.size)
        both_j = np.tile(changed, changed.size)
        acc_i, acc_j = legs.kind[both_i] >= 2, legs.kind[both_j] >= 2
        ok = legs.owner[both_i] != legs.owner[both_j]
        for pc, sel in (
            (PairClass.CIRCULATION, ~acc_i & ~acc_j),
            (PairClass.ACCESS, acc_i ^ acc_j),
            (PairClass.PADS, acc_i & acc_j),
        ):
            cand[pc] = [(i[~mask[j]], j[~mask[j]]) for i, j in cand[pc]]
            cand[pc].append((both_i[sel & ok], both_j[sel & ok]))
        flat = {
            pc: (np.concatenate([c[0] for c in cs]), np.concatenate([c[1] for c in cs]))
            for pc, cs in cand.items()
        }
        all_i = np.concatenate([f[0] for f in flat.values()]).astype(np.int64)
        all_j = np.concatenate([f[1] for f in flat.values()]).astype(np.int64)
        all_d = (
            segment_distance(legs.p0[all_i], legs.p1[all_i], legs.p0[all_j], legs.p1[all_j])[0]
            if all_i.size
            else np.zeros(0)
        )
        near: dict[PairClass, NearSet] = {}
        at = 0
        for pc, (i, _) in flat.items():
            sl = slice(at, at + i.size)
            at += i.size
            old = self.near[pc]
            if pc is PairClass.PADS and rows_a.size == 0:
                near[pc] = old  # no launch/landing leg moved: not one pad pair changed
                continue
            updated = old.replaced(mask, all_i[sl], all_j[sl], all_d[sl])
            if len(updated) == 0 and len(old) > 0:
                kernel = base.with_legs(changed, legs.p0[changed], legs.p1[changed])
                updated = self._build_class(new_plan, kernel, legs, pc)
            near[pc] = updated
        lazy = _LazyKernel(base, changed, legs.p0[changed], legs.p1[changed])
        return Clearance(plan=new_plan, near=near, method="incremental", _legs=legs, _kernel=lazy)

    @staticmethod
    def _hits(
        base: PairKernel, rows: Rows, idx: IntArray, cols: slice, limit: float
    ) -> tuple[IntArray, IntArray]:
        if idx.size == 0:
            return idx, idx
        ri, ci = base.box_hits(rows, cols, limit, axes=2)  # heights rarely separate these
        return idx[ri], (ci + cols.start).astype(np.int64)

    # -- figures -----------------------------------------------------------------------------
    def class_min(self, pc: PairClass) -> float:
        ns = self.near[pc]
        if len(ns):
            return float(ns.d.min())
        return float("inf")

    def worst(self, count: int = 5) -> list[ClosestPair]:
        """The ``count`` closest pairs over all classes plus the closest of each class,
        closest first (one batched pass)."""
        cands: list[tuple[float, PairClass, int, int]] = []
        for pc, ns in self.near.items():
            for pos in ns.smallest(count):
                cands.append((float(ns.d[pos]), pc, int(ns.i[pos]), int(ns.j[pos])))
        cands.sort(key=_pair_order)
        # the overall closest, and each class's closest so every figure can name its pair
        firsts = [
            next(c for c in cands if c[1] is pc)
            for pc in PairClass
            if any(c[1] is pc for c in cands)
        ]
        cands = sorted(dict.fromkeys([*cands[:count], *firsts]), key=_pair_order)
        return [
            ClosestPair(
                leg_a=a,
                leg_b=b,
                distance_m=d,
                pair_class=pc,
                legs=self._legs,
                frame=self.plan.frame,
            )
            for d, pc, a, b in cands
        ]

    def access_conflicts(self) -> tuple[tuple[int, int], ...]:
        """Drone pairs whose launch/landing legs come closer than the requirement."""
        ns = self.near[PairClass.PADS]
        bad = ns.d < self.plan.requirement_m
        owners = self._legs.owner
        pairs = {
            tuple(sorted((int(owners[a]), int(owners[b]))))
            for a, b in zip(ns.i[bad], ns.j[bad], strict=True)
        }
        return tuple(sorted(pairs))  # type: ignore[arg-type]

    def report(self, *, worst: int = 5) -> ClearanceReport:
        """The figures; ``worst`` is how many closest pairs to describe (1 on the edit path)."""
        cfg = self.plan.config
        req = cfg.requirement_m
        circ = self.class_min(PairClass.CIRCULATION)
        acc = self.class_min(PairClass.ACCESS)
        pads = self.class_min(PairClass.PADS)
        time_divided = cfg.pads.layout == "site"
        pairs = self.worst(max(worst, 1))
        closest = pairs[0] if pairs else None
        ok = circ >= req and acc >= req and (pads >= req or time_divided)
        return ClearanceReport(
            requirement_m=req,
            separation_m=cfg.separation_m,
            corridor_m=cfg.corridor_m,
            min_m=min(circ, acc, pads),
            circulation_min_m=circ,
            access_min_m=acc,
            pads_min_m=pads,
            pads_time_divided=time_divided,
            closest=closest,
            worst_pairs=tuple(pairs),
            method=self.method,
            ok=bool(ok),
        )


_CLASS_RANK = {pc: r for r, pc in enumerate(PairClass)}


def _pair_order(c: tuple[float, PairClass, int, int]) -> tuple[float, int, int, int]:
    """Closest first; exact ties (every rotation of a symmetric pair) by class and legs, so the
    same plan names the same pair in every run."""
    return (c[0], _CLASS_RANK[c[1]], c[2], c[3])


def _t3(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
