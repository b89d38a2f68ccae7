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

import numpy as np

from ocu.planning.leg import LegKind, LegSet
from ocu.planning.plan import Plan
from ocu.safety.nearset import BoolArray, FloatArray, IntArray, NearSet, PairClass
from ocu.safety.search import all_pairs_near, radius_near
from ocu.safety.segment import PairKernel
from ocu.safety.symmetry import is_symmetric, symmetric_near


@dataclass(frozen=True, slots=True)
class ClosestPair:
    """A pair of legs of different drones and their closest points."""

    leg_a: int
    leg_b: int
    leg_a_text: str
    leg_b_text: str
    distance_m: float
    point_a: tuple[float, float, float]  #: ENU metres
    point_b: tuple[float, float, float]
    where: tuple[float, float, float]  #: lat, lon, relative altitude of the midpoint
    pair_class: PairClass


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

    def verdict(self) -> str:
        """One plain sentence: PASS/FAIL, the figure, the pair and what to do."""
        req = (
            f"{self.requirement_m:.2f} m (separation {self.separation_m:g} m + 2 x corridor "
            f"{self.corridor_m:g} m)"
        )
        c = self.closest
        pair = f" between {c.leg_a_text} and {c.leg_b_text}" if c else ""
        if self.ok:
            extra = ""
            if self.pads_time_divided and self.pads_min_m < self.requirement_m:
                extra = (
                    f"; launch/landing legs come within {self.pads_min_m:.2f} m of each other"
                    " and rely on the time-division launch schedule"
                )
            return f"PASS: minimum clearance {self.min_m:.2f} m{pair} meets {req}{extra}."
        return (
            f"FAIL: minimum clearance {self.min_m:.3f} m{pair} is below {req}. Raise H - L, "
            "enlarge the radius, choose another n, or fly fewer drones per cell "
            "(`ocu plan --advise` shows what works)."
        )


@dataclass(frozen=True)
class Clearance:
    """A certificate for one plan: per-class near sets over the plan's legs."""

    plan: Plan
    kernel: PairKernel
    near: dict[PairClass, NearSet]
    method: str
    _legs: LegSet = field(repr=False)

    # -- construction ------------------------------------------------------------------------
    @classmethod
    def build(cls, plan: Plan) -> Clearance:
        legs = plan.legs
        kernel = PairKernel(legs.p0, legs.p1, legs.owner)
        near = {pc: cls._build_class(plan, kernel, legs, pc) for pc in PairClass}
        symmetric = len(plan.cells) == 1 and is_symmetric(plan.cells[0])
        method = "symmetric" if symmetric else "all-pairs"
        return cls(plan=plan, kernel=kernel, near=near, method=method, _legs=legs)

    @staticmethod
    def _build_class(plan: Plan, kernel: PairKernel, legs: LegSet, pc: PairClass) -> NearSet:
        circ, acc = legs.indices(legs.circulation), legs.indices(legs.access)
        if pc is PairClass.CIRCULATION:
            if len(plan.cells) == 1 and is_symmetric(plan.cells[0]):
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
        so the figures equal those of :meth:`build` on ``new_plan``. Circulation pairs go
        through the dense kernel (long chords defeat any box filter); pairs with a short
        launch/landing leg are first filtered by bounding boxes.
        """
        legs = new_plan.legs
        kernel = self.kernel.with_legs(changed, legs.p0[changed], legs.p1[changed])
        circ, acc = legs.circulation, legs.access
        is_acc = legs.kind[changed] >= int(LegKind.TAKEOFF)
        rows_c, rows_a = changed[~is_acc], changed[is_acc]
        lim = {pc: ns.limit for pc, ns in self.near.items()}
        # circulation: changed a1/a2 legs against every a1/a2 leg
        d2 = kernel.squared(rows_c, circ)
        ri, ci = np.nonzero(d2 <= lim[PairClass.CIRCULATION] ** 2 + kernel.tol_sq)
        pairs = {PairClass.CIRCULATION: (rows_c[ri], (ci + circ.start).astype(np.int64))}
        # access: changed a1/a2 x access legs, changed access x a1/a2; pads: access x access
        la, lb = kernel.box_pairs(rows_c, acc, lim[PairClass.ACCESS])
        lc, ld = kernel.box_pairs(rows_a, circ, lim[PairClass.ACCESS])
        pairs[PairClass.ACCESS] = (np.concatenate([la, lc]), np.concatenate([lb, ld]))
        pairs[PairClass.PADS] = kernel.box_pairs(rows_a, acc, lim[PairClass.PADS])
        all_i = np.concatenate([p[0] for p in pairs.values()])
        all_j = np.concatenate([p[1] for p in pairs.values()])
        all_d = kernel.exact(all_i, all_j)[0] if all_i.size else np.zeros(0)
        mask: BoolArray = np.zeros(len(legs), dtype=bool)
        mask[changed] = True
        near: dict[PairClass, NearSet] = {}
        at = 0
        for pc, (i, _) in pairs.items():
            sl = slice(at, at + i.size)
            at += i.size
            old = self.near[pc]
            updated = old.replaced(mask, all_i[sl], all_j[sl], all_d[sl])
            if len(updated) == 0 and len(old) > 0:
                updated = self._build_class(new_plan, kernel, legs, pc)
            near[pc] = updated
        return Clearance(plan=new_plan, kernel=kernel, near=near, method="incremental", _legs=legs)

    # -- figures -----------------------------------------------------------------------------
    def class_min(self, pc: PairClass) -> float:
        ns = self.near[pc]
        if len(ns):
            return float(ns.d.min())
        return float("inf")

    def _pair(self, pc: PairClass, pos: int) -> ClosestPair:
        ns = self.near[pc]
        a, b = int(ns.i[pos]), int(ns.j[pos])
        d, s, t = self.kernel.exact(np.array([a]), np.array([b]))
        legs = self._legs
        pa = legs.p0[a] + s[0] * (legs.p1[a] - legs.p0[a])
        pb = legs.p0[b] + t[0] * (legs.p1[b] - legs.p0[b])
        where = self.plan.frame.to_geodetic((pa + pb) / 2.0)
        return ClosestPair(
            leg_a=a,
            leg_b=b,
            leg_a_text=legs.describe(a),
            leg_b_text=legs.describe(b),
            distance_m=float(d[0]),
            point_a=_t3(pa),
            point_b=_t3(pb),
            where=_t3(where),
            pair_class=pc,
        )

    def worst(self, count: int = 5) -> list[ClosestPair]:
        """The ``count`` closest pairs over all classes, closest first."""
        cands: list[tuple[float, PairClass, int]] = []
        for pc, ns in self.near.items():
            for pos in ns.smallest(count):
                cands.append((float(ns.d[pos]), pc, int(pos)))
        cands.sort(key=lambda x: x[0])
        return [self._pair(pc, pos) for _, pc, pos in cands[:count]]

    def access_conflicts(self) -> tuple[tuple[int, int], ...]:
        """Drone pairs whose launch/landing legs come closer than the requirement."""
        ns = self.near[PairClass.PADS]
        bad = ns.d < self.plan.requirement_m
        owners = self.kernel.owner
        pairs = {
            tuple(sorted((int(owners[a]), int(owners[b]))))
            for a, b in zip(ns.i[bad], ns.j[bad], strict=True)
        }
        return tuple(sorted(pairs))  # type: ignore[arg-type]

    def report(self) -> ClearanceReport:
        cfg = self.plan.config
        req = cfg.requirement_m
        circ = self.class_min(PairClass.CIRCULATION)
        acc = self.class_min(PairClass.ACCESS)
        pads = self.class_min(PairClass.PADS)
        time_divided = cfg.pads.layout == "site"
        worst = self.worst(5)
        closest = worst[0] if worst else None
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
            worst_pairs=tuple(worst),
            method=self.method,
            ok=bool(ok),
        )


def _t3(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
