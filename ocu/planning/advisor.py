"""The swarm-size advisor: which n, which H - L or radius reaches the separation — or none.

The circulant's clearance shrinks like (H - L) / (k - 1) (DESIGN.md): under a legal ceiling a
single cell cannot keep a real separation for many drones. Operators need to know before they
pick a swarm size. Figures come from the same certificate code as every plan (circulation legs
of an evenly spaced cell, computed through its symmetry).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ocu.planning.cell import Cell
from ocu.planning.vertex import place_on_circle
from ocu.safety.segment import PairKernel
from ocu.safety.symmetry import symmetric_near


def circulation_clearance(*, k: int, n: int, radius: float, low: float, high: float) -> float:
    """Minimum distance between a1/a2 legs of different drones for an evenly spaced cell."""
    xy = place_on_circle(center=(0.0, 0.0), radius=radius, n=n, bearing_deg=0.0)
    cell = Cell(
        index=0,
        k=k,
        n=n,
        first_drone=0,
        xy=xy,
        low=low,
        high=high,
        center=(0.0, 0.0),
        radius=radius,
    )
    a1s, a1e, a2s, a2e = cell.leg_endpoints()
    j = np.arange(n)
    owner = np.concatenate([j % k, (j - 1) % k])
    kernel = PairKernel(np.concatenate([a1s, a2s]), np.concatenate([a1e, a2e]), owner)
    return float(symmetric_near(kernel, cell, 0).d.min())


@dataclass(frozen=True, slots=True)
class Option:
    n: int
    clearance_m: float
    ok: bool


@dataclass(frozen=True, slots=True)
class Advice:
    k: int
    radius_m: float
    low_m: float
    high_m: float
    ceiling_m: float
    requirement_m: float
    options: tuple[Option, ...]
    best: Option
    high_needed_m: float | None  #: lowest H reaching the requirement (None: impossible)
    high_needed_n: int | None  #: the n at which that H works
    radius_needed_m: float | None  #: smallest radius reaching it at this H - L (None: none)
    radius_needed_n: int | None

    def words(self) -> str:
        b = self.best
        lines = [
            f"best n = {b.n}: circulation clearance {b.clearance_m:.2f} m "
            f"(requirement {self.requirement_m:.2f} m) — {'OK' if b.ok else 'too small'}"
        ]
        if not b.ok:
            if self.high_needed_m is not None:
                lines.append(
                    f"raise H to {self.high_needed_m:.1f} m (H - L = "
                    f"{self.high_needed_m - self.low_m:.1f} m) at n = {self.high_needed_n}"
                )
            else:
                lines.append(f"no H under the ceiling {self.ceiling_m:g} m reaches it at any n")
            if self.radius_needed_m is not None:
                lines.append(
                    f"or enlarge the radius to {self.radius_needed_m:.0f} m at n = "
                    f"{self.radius_needed_n}"
                )
            else:
                lines.append("no radius reaches it at this H - L (the altitude gap is the limit)")
            if self.high_needed_m is None and self.radius_needed_m is None:
                lines.append(f"impossible for k = {self.k} in one cell: fly fewer drones per cell")
        return "; ".join(lines)


def _bisect(f: object, lo: float, hi: float, target: float, steps: int = 50) -> float | None:
    assert callable(f)
    if f(hi) < target:
        return None
    if f(lo) >= target:
        return lo
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if f(mid) >= target:
            hi = mid
        else:
            lo = mid
    return hi


def advise(
    *,
    k: int,
    radius: float,
    low: float,
    high: float,
    ceiling: float,
    requirement: float,
    max_q: int = 12,
) -> Advice:
    """Clearance for each admissible n = q k (q = 2..max_q) and what it takes to pass."""
    options = []
    for q in range(2, max_q + 1):
        c = circulation_clearance(k=k, n=q * k, radius=radius, low=low, high=high)
        options.append(Option(n=q * k, clearance_m=c, ok=c >= requirement))
    best = max(options, key=lambda o: o.clearance_m)
    # the limiting pair changes with n (an a2 crossing gains with H - L, a shared-vertex pair
    # does not), so search every n and keep the cheapest fix
    highs: list[tuple[float, int]] = []
    radii: list[tuple[float, int]] = []
    for o in options:
        nn = o.n

        def by_high(h: float, nn: int = nn) -> float:
            return circulation_clearance(k=k, n=nn, radius=radius, low=low, high=h)

        def by_radius(r: float, nn: int = nn) -> float:
            return circulation_clearance(k=k, n=nn, radius=r, low=low, high=high)

        h = _bisect(by_high, high, max(ceiling, high), requirement)
        if h is not None:
            highs.append((h, nn))
        r = _bisect(by_radius, radius, radius * 100.0, requirement)
        if r is not None:
            radii.append((r, nn))
    hn = min(highs) if highs else None
    rn = min(radii) if radii else None
    return Advice(
        k=k,
        radius_m=radius,
        low_m=low,
        high_m=high,
        ceiling_m=ceiling,
        requirement_m=requirement,
        options=tuple(options),
        best=best,
        high_needed_m=hn[0] if hn else None,
        high_needed_n=hn[1] if hn else None,
        radius_needed_m=rn[0] if rn else None,
        radius_needed_n=rn[1] if rn else None,
    )


#: the cell radii tried for a plan of many cells (m)
RADII_M: tuple[float, ...] = tuple(float(r) for r in range(20, 401, 5))


@dataclass(frozen=True, slots=True)
class CellShape:
    """A cell that works on its own: ``k`` drones, ``n`` vertices, ``radius_m``, clearing its
    legs by ``clearance_m``; ``capacity`` of them fit the area at the densest lattice."""

    k: int
    n: int
    radius_m: float
    clearance_m: float
    cells: int  #: cells the swarm needs
    capacity: int

    @property
    def fits(self) -> bool:
        return self.capacity >= self.cells


@dataclass(frozen=True, slots=True)
class CellsAdvice:
    """For each drones-per-cell, the smallest cell that clears the requirement (or none), and
    the one chosen: the most drones per cell whose cells fit the area."""

    drones: int
    requirement_m: float
    shapes: tuple[CellShape, ...]
    unclear: tuple[int, ...]  #: drones-per-cell no radius tried clears
    chosen: CellShape | None
    indivisible: tuple[int, ...] = ()  #: drones-per-cell that do not divide ``drones``

    def words(self) -> str:
        if self.chosen is not None:
            c = self.chosen
            limit = next((s for s in self.shapes if s.k > c.k), None)
            why = (
                f"; {limit.k} per cell would need {limit.cells} cells of {limit.radius_m:g} m, "
                f"and the area holds {limit.capacity}"
                if limit is not None
                else ""
            )
            if self.unclear and self.unclear[0] > c.k and limit is None:
                why = f"; {self.unclear[0]} per cell clears no radius at this H - L"
            return (
                f"{c.cells} cells of {c.k} drones, n = {c.n}, radius {c.radius_m:g} m: each "
                f"clears its legs by {c.clearance_m:.2f} m (requirement "
                f"{self.requirement_m:.2f} m){why}"
            )
        if not self.shapes and not self.unclear:
            tried = ", ".join(str(k) for k in self.indivisible)
            return f"{self.drones} drones do not split into cells of {tried}: give a multiple"
        if not self.shapes:
            return (
                f"no cell of {min(self.unclear, default=3)} or more drones clears "
                f"{self.requirement_m:.2f} m at this H - L: raise H - L, or lower the separation"
            )
        best = max(self.shapes, key=lambda s: s.capacity / s.cells)
        return (
            f"the area is the limit: the best, {best.k} per cell ({best.cells} cells of "
            f"{best.radius_m:g} m), fits {best.capacity}: enlarge the area or fly fewer drones"
        )


def advise_cells(
    *, drones: int, low: float, high: float, requirement: float,
    capacity: Callable[[float], int], ks: Sequence[int] = range(3, 9),
    ns: Callable[[int], Sequence[int]] = lambda k: (2 * k, 3 * k, 4 * k),
    radii: Sequence[float] = RADII_M,
) -> CellsAdvice:  # fmt: skip
    """For each k in ``ks`` dividing ``drones`` and each n of ``ns(k)``: the smallest radius
    whose circulation clearance meets ``requirement``; ``capacity(radius)`` says how many such
    cells the area holds. Chosen: the largest k that fits."""
    shapes: list[CellShape] = []
    unclear: list[int] = []
    indivisible = [k for k in ks if drones % k]
    for k in ks:
        if drones % k:
            continue
        best: CellShape | None = None
        for n in ns(k):
            for r in radii:
                if best is not None and r >= best.radius_m:
                    break
                c = circulation_clearance(k=k, n=n, radius=r, low=low, high=high)
                if c >= requirement:
                    best = CellShape(k, n, r, c, drones // k, capacity(r))
                    break
        if best is None:
            unclear.append(k)
        else:
            shapes.append(best)
    fitting = [s for s in shapes if s.fits]
    chosen = max(fitting, key=lambda s: (s.k, -s.n)) if fitting else None
    return CellsAdvice(
        drones, requirement, tuple(shapes), tuple(unclear), chosen, tuple(indivisible)
    )
