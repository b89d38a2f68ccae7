"""Rotation: when each swarm ID changes airframe, so that recharges never leave a vertex alone.

Vertex j of a cell is passed low by drone j mod k and high by drone (j - 1) mod k, half a round
apart on the staggered schedule. While one of the two is away its vertices are still passed
once a round by the other; only when both are away together does a vertex wait longer. So the
rule is about *neighbours* (drones a and a + 1 of a cell, cyclically).

An **away window** of drone a runs from its departure (the i^1 pass at which it leaves its cycle
to land) to its return (the i^1 pass at which it, or the airframe that took its ID, starts
flying the cycle again). A swap with a charged spare keeps the window to one round: the spare
launches so that it reaches i^1 one round after the tired airframe left it, at the very phase
the tired one would have passed there — never earlier, since two airframes of one ID are not
separated by the certificate, but one round later the tired airframe is on its pad.

Two neighbours' windows must lie ``apart_s`` apart (half a round and a margin): drone a misses
one pass of a shared vertex, drone b the next one only if b's window began within half a round
of a's end. The onboard energy decision cannot be delayed, only brought forward: when two
neighbours would be away too close together, the one leaving first is told to land at an
earlier pass (STOP for that drone: it lands at its next pass home), the latest pass that keeps
both windows apart. What cannot be kept apart is forecast (:func:`unvisited`) and said.

Times are mission seconds on any common clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

APART_MARGIN = 0.1  #: windows of neighbours lie half a round and this share of a round apart


@dataclass(frozen=True, slots=True)
class Duty:
    """One drone as the rotation sees it."""

    drone: int
    round_s: float
    depart_s: float | None  #: when it leaves its cycle (past or forecast); None: not known
    back_s: float | None  #: when its ID flies the cycle again; None: not known (not soon)
    next_pass_s: float | None = None  #: its next i^1 pass while on its cycle (None: away)
    told: bool = False  #: already told to land at its next pass (its departure is fixed)

    @property
    def movable(self) -> bool:
        """On its cycle, with a forecast departure later than its next pass."""
        return (
            not self.told
            and self.next_pass_s is not None
            and self.depart_s is not None
            and math.isfinite(self.depart_s)
            and self.depart_s > self.next_pass_s + 1e-6
        )

    def window(self) -> tuple[float, float] | None:
        if self.depart_s is None:
            return None
        return (self.depart_s, math.inf if self.back_s is None else self.back_s)


ROUNDS_EPS = 1e-6  #: a count of rounds this close to a whole number is that number
#: an ID's launch found at most this share of a round past the instant that puts it at its
#: phase leaves at once (its ID that much behind, taken back at its next launch) rather than a
#: round later at its next phase: the 8-hour soak's swaps whose airframes were charged a few
#: seconds too late waited a round, and their vertices 1.57 rounds
LATE_SHARE = 0.25


def apart_s(round_s: float) -> float:
    """How far apart two neighbours' away windows must lie."""
    return round_s * (0.5 + APART_MARGIN)


def clash(w1: tuple[float, float], w2: tuple[float, float], apart: float) -> bool:
    """Two away windows closer than ``apart`` (or overlapping)."""
    return w2[0] < w1[1] + apart and w1[0] < w2[1] + apart


def departure_s(
    *, now_s: float, next_pass_s: float, round_s: float, left: float, round_cost: float,
    need: float,
) -> float:  # fmt: skip
    """The i^1 pass at which the onboard rule 5 will bring the drone home: it flies another
    round at a pass while it holds ``need`` (fractions of its battery), and each round costs
    ``round_cost``; the part of the round still ahead of it is paid first."""
    share = min(max((next_pass_s - now_s) / round_s, 0.0), 1.0) if round_s > 0 else 0.0
    have = left - round_cost * share
    if have < need:
        return next_pass_s
    if round_cost <= 0.0:
        return math.inf
    # another round at pass m (0: the next) while have - m x cost >= need
    m = math.floor((have - need) / round_cost) + 1
    while m > 1 and have - (m - 1) * round_cost < need:
        m -= 1
    while have - m * round_cost >= need:
        m += 1
    return next_pass_s + round_s * m


def neighbours(first_drone: int, k: int, drone: int) -> tuple[int, int]:
    """The two drones of its cell that share vertices with ``drone``."""
    i = drone - first_drone
    return first_drone + (i - 1) % k, first_drone + (i + 1) % k


AwayFn = Callable[[Duty, float], float]
#: (drone a, its window, drone b, its window) -> whether their shared vertices wait too long
ClashFn = Callable[[int, tuple[float, float], int, tuple[float, float]], bool]


@dataclass(frozen=True, slots=True)
class SharedPasses:
    """The exact rule for one cell: drone a misses its passes over a shared vertex j at
    ``depart + x_j + m T`` while its ID is away, drone b at ``depart + y_j + m T``. A vertex waits
    longer than a round only when two of its consecutive passes are missed, and consecutive
    passes lie within a round of each other while the next ones lie over a round apart: so the
    missed passes of the two must keep more than a round apart."""

    round_s: float
    offsets: Mapping[tuple[int, int], Sequence[tuple[float, float]]]  #: (a, b) -> [(x_j, y_j)]

    def _misses(self, w: tuple[float, float], x: float) -> tuple[float, float] | None:
        first = w[0] + (x if x > 0.0 else self.round_s)  # its i^1: passed as it leaves
        if first >= w[1]:
            return None  # back before that pass came round
        if math.isinf(w[1]):
            return (first, math.inf)
        # (on the wall clock a whole number of rounds reads 1.0000001: ceil took it for 2)
        last = math.ceil((w[1] - first) / self.round_s - ROUNDS_EPS) - 1
        return (first, first + self.round_s * last)

    def __call__(self, a: int, wa: tuple[float, float], b: int, wb: tuple[float, float]) -> bool:
        pairs = self.offsets.get((a, b))
        if pairs is None:
            pairs = [(y, x) for x, y in self.offsets.get((b, a), ())]
        t = self.round_s
        for x, y in pairs:
            ma, mb = self._misses(wa, x), self._misses(wb, y)
            if ma is None or mb is None:
                continue
            if not (mb[0] > ma[1] + t or ma[0] > mb[1] + t):
                return True
        return False


def _gone(d: Duty, at: float, away_s: AwayFn | None) -> tuple[float, float]:
    return (at, at + (away_s(d, at) if away_s is not None else d.round_s))


def _expected(d: Duty, away_s: AwayFn | None) -> tuple[float, float] | None:
    """The away window of a departure that can no longer move (told home, or gone): its
    return when known, else the one ``away_s`` forecasts — not never. Left open, the
    neighbours of a drone just told home could keep clear of it at no pass, fell back to
    their batteries' forecasts off their slots, and were alarmed as away together with it
    until its swap was timed."""
    if d.depart_s is None:
        return None
    if d.back_s is not None or not math.isfinite(d.depart_s):
        return d.window()
    return _gone(d, d.depart_s, away_s)


@dataclass(frozen=True, slots=True)
class Pattern:
    """A rotation fixed in advance: drone d leaves only at its passes of index ``m`` with
    ``m % period == slot[d]`` (index 0: its first pass on the schedule). A sortie then flies
    ``period - 1`` rounds and its ID is away one; neighbours' slots are chosen (:func:`pattern`)
    so that their missed passes always lie more than a round apart — no vertex ever misses two
    passes in a row, for as long as a charged airframe is ready at every departure."""

    period: int
    slot: Mapping[int, int]

    def allows(self, drone: int, index: int) -> bool:
        s = self.slot.get(drone)
        return s is None or index % self.period == s


def pattern(
    period: int, drones: Sequence[int], round_s: float,
    offsets: Callable[[int, int], Sequence[float]],
) -> Pattern | None:  # fmt: skip
    """Slots for a cell's ring ``drones`` (in ring order) with this period, or None when none
    keeps every pair apart. ``offsets(a, b)``: for each vertex a and its next b share, the time
    from a's pass there to b's when both are at the same pass index. Leaving at indices ``ma``
    and ``mb``, their missed passes lie ``(mb - ma) T + offset`` apart: that must exceed T in
    magnitude for every shared vertex and every pair of their departures."""
    k = len(drones)
    if period < 2 or k < 2:
        return None

    def fits(a: int, b: int, d: int) -> bool:
        return all(
            abs((d + q * period) * round_s + o) > round_s * (1.0 + 1e-9)
            for o in offsets(a, b) for q in range(-3, 4)
        )  # fmt: skip

    ok = [[fits(drones[i], drones[(i + 1) % k], d) for d in range(period)] for i in range(k)]

    def cost(c: int) -> int:  # rounds a first sortie of period - 1 rounds loses at slot c
        return (period - 1 - c) % period

    # a ring: try every slot of the first drone, walk keeping the cheapest way to each slot,
    # close the ring; the cheapest pattern lets the first sorties fly longest
    best: tuple[int, list[int]] | None = None
    for c0 in range(period):
        reach: list[dict[int, tuple[int, int]]] = [{c0: (cost(c0), -1)}]
        for i in range(1, k):
            nxt: dict[int, tuple[int, int]] = {}
            for c_prev, (total, _) in reach[-1].items():
                for c in range(period):
                    if ok[i - 1][(c - c_prev) % period]:
                        got = total + cost(c)
                        if c not in nxt or got < nxt[c][0]:
                            nxt[c] = (got, c_prev)
            if not nxt:
                return None
            reach.append(nxt)
        ends = [(t, c) for c, (t, _) in reach[-1].items() if ok[k - 1][(c0 - c) % period]]
        if not ends:
            continue
        total, last = min(ends)
        if best is not None and best[0] <= total:
            continue
        slots = [0] * k
        slots[-1] = last
        for i in range(k - 1, 0, -1):
            slots[i - 1] = reach[i][slots[i]][1]
        best = (total, slots)
    if best is None:
        return None
    return Pattern(period, {d: c for d, c in zip(drones, best[1], strict=True)})


def _window_clash(duties: Mapping[int, Duty]) -> ClashFn:
    def judge(a: int, wa: tuple[float, float], b: int, wb: tuple[float, float]) -> bool:
        return clash(wa, wb, apart_s(duties[a].round_s))

    return judge


IndexFn = Callable[[int, float], int]  #: (drone, a pass time) -> that pass's index


def plan_departures(
    duties: Mapping[int, Duty], ring: Callable[[int], Iterable[int]],
    away_s: AwayFn | None = None, clashes: ClashFn | None = None,
    rota: tuple[Pattern, IndexFn] | None = None,
) -> dict[int, float | None]:  # fmt: skip
    """The pass at which each drone is to leave its cycle. Departures that cannot move are
    taken as they are; then, latest forecast first (a departure can only come earlier), each
    drone keeps its forecast if its window is clear of every neighbour's placed so far, else
    takes the latest earlier pass that is (its forecast again when none is: the clash is then
    forecast by :func:`unvisited`). With a ``rota`` (a :class:`Pattern` and each pass's
    index), a drone leaves at the latest clear pass its pattern allows before its forecast:
    proactively, since clashes left to appear do not die out (flown on simulated time, the
    worst gap stays 1.5 rounds however many spares)."""
    placed: dict[int, tuple[float, float]] = {}
    out: dict[int, float | None] = {}
    movable = []
    for d in duties.values():
        w = _expected(d, away_s)
        out[d.drone] = d.depart_s
        if d.movable:
            movable.append(d)
        elif w is not None:
            placed[d.drone] = w
    judge = clashes or _window_clash(duties)
    by_id = {d.drone: d for d in movable}

    def latest_clear(d: Duty, below: float, avoid: dict[int, tuple[float, float]]) -> float | None:
        """The latest pass of ``d`` at or before ``below`` clear of the windows ``avoid``."""
        assert d.next_pass_s is not None
        near = [(b, w) for b in ring(d.drone) if (w := avoid.get(b)) is not None and b != d.drone]
        # (passes on the wall clock, ~1.8e9 s: a whole number of rounds reads 1.99999999;
        # 1e-9 took it for 1, and the one-pass-short rule then sent a drone home at once)
        m = math.floor((below - d.next_pass_s) / d.round_s + ROUNDS_EPS)
        for k in range(m, -1, -1):
            at = d.next_pass_s + k * d.round_s
            if rota is not None and not rota[0].allows(d.drone, rota[1](d.drone, at)):
                continue
            w = _gone(d, at, away_s)
            if not any(judge(d.drone, w, b, bw) for b, bw in near):
                return w[0]
        if rota is not None and m >= 1:
            # no slot before its forecast: leaving at the pass just before a slot, the next
            # sortie could never reach it (it would have to fly a whole period); one pass
            # earlier, it can — when that keeps clear of the neighbours too (taken regardless,
            # two neighbours of the soak were both sent home at their second pass)
            at = d.next_pass_s + m * d.round_s
            if rota[0].allows(d.drone, rota[1](d.drone, at) + 1):
                w = _gone(d, at - d.round_s, away_s)
                if not any(judge(d.drone, w, b, bw) for b, bw in near):
                    return w[0]
        return None

    movable.sort(key=lambda d: (-(d.depart_s or 0.0), d.drone))
    for a in movable:
        assert a.depart_s is not None and a.next_pass_s is not None
        at = latest_clear(a, a.depart_s, placed)
        if at is None and rota is None:
            # no pass of its own clears its neighbours: let a neighbour placed before it (and
            # still movable) leave earlier instead, clear of this one's forecast
            mine = _gone(a, a.depart_s, away_s)
            for b in ring(a.drone):
                bd = by_id.get(b)
                if bd is None or b not in placed or not judge(a.drone, mine, b, placed[b]):
                    continue
                trial = {**placed, a.drone: mine}
                del trial[b]
                moved = latest_clear(bd, placed[b][0] - bd.round_s, trial)
                if moved is not None:
                    placed[b] = _gone(bd, moved, away_s)
                    out[b] = moved
            at = latest_clear(a, a.depart_s, placed)
        chosen = _gone(a, a.depart_s if at is None else at, away_s)
        out[a.drone] = chosen[0]
        placed[a.drone] = chosen
    return out


def retire_now(
    duties: Mapping[int, Duty], ring: Callable[[int], Iterable[int]],
    *, away_s: AwayFn | None = None, clashes: ClashFn | None = None,
    rota: tuple[Pattern, IndexFn] | None = None,
) -> list[int]:  # fmt: skip
    """The drones to tell now to land at their next pass: those whose planned departure is
    that pass, earlier than the onboard decision would bring them home. ``ring(d)`` gives d's
    neighbours; ``away_s(duty, depart)`` how long its ID is away if it leaves at ``depart``
    (default one round: a charged airframe takes over); ``clashes`` which windows are too
    close (default: :func:`clash` with :func:`apart_s`; :class:`SharedPasses` is exact)."""
    return _retiring(duties, plan_departures(duties, ring, away_s, clashes, rota), rota)


def _retiring(
    duties: Mapping[int, Duty], plan: Mapping[int, float | None],
    rota: tuple[Pattern, IndexFn] | None = None,
) -> list[int]:  # fmt: skip
    """The drones whose planned departure is their next pass and needs telling: earlier than
    their battery would bring them home, or — with a ``rota`` — where their battery is
    forecast to bring them home at a pass of their slot: a forecast can be short of what the
    airframe holds, and one left to its battery then flew on a round, off its slot (the
    soak's strong airframes flew a fourth round for a 3-round forecast)."""
    out = []
    for a in duties.values():
        at, nxt = plan[a.drone], a.next_pass_s
        if at is None or nxt is None or abs(at - nxt) >= 1e-6:
            continue
        if a.movable:
            out.append(a.drone)
        elif (
            rota is not None and not a.told and a.depart_s is not None
            and abs(a.depart_s - nxt) < 1e-6 and rota[0].allows(a.drone, rota[1](a.drone, nxt))
        ):  # fmt: skip
            out.append(a.drone)
    return out


def planned(
    duties: Mapping[int, Duty], ring: Callable[[int], Iterable[int]],
    *, away_s: AwayFn | None = None, clashes: ClashFn | None = None,
    rota: tuple[Pattern, IndexFn] | None = None,
) -> dict[int, Duty]:  # fmt: skip
    """Every duty with its planned departure and return (the forecast the operator sees)."""
    return _forecast(duties, plan_departures(duties, ring, away_s, clashes, rota), away_s)


def _forecast(
    duties: Mapping[int, Duty], plan: Mapping[int, float | None], away_s: AwayFn | None
) -> dict[int, Duty]:
    """Each duty with its planned departure and the return that departure gives (``away_s``),
    as :func:`plan_departures` placed it: a departure kept as forecast, and one already under
    way whose return is not timed yet (:func:`_expected`), get theirs too. Left open, their
    windows ran to the end of time, every neighbour clashed with them, and the coverage alarm
    fired for every pair of the 8-hour soak once per quiet period (61 times in 5.65 h with no
    gap over 1.01 rounds)."""
    out = {}
    for a in duties.values():
        at = plan[a.drone]
        if at is None or not math.isfinite(at) or (at == a.depart_s and a.back_s is not None):
            out[a.drone] = a
        else:
            out[a.drone] = replace(a, depart_s=at, back_s=_gone(a, at, away_s)[1])
    return out


def rotation(
    duties: Mapping[int, Duty], ring: Callable[[int], Iterable[int]],
    *, away_s: AwayFn | None = None, clashes: ClashFn | None = None,
    rota: tuple[Pattern, IndexFn] | None = None,
) -> tuple[list[int], dict[int, Duty]]:  # fmt: skip
    """:func:`retire_now` and :func:`planned` of one plan of the departures (the service
    needs both each time it staggers)."""
    plan = plan_departures(duties, ring, away_s, clashes, rota)
    return _retiring(duties, plan, rota), _forecast(duties, plan, away_s)


@dataclass(frozen=True, slots=True)
class Alone:
    """Two neighbours forecast away too close together: their shared vertices wait longer."""

    drones: tuple[int, int]
    from_s: float
    until_s: float  #: inf: one of them has no airframe to come back with

    def words(self) -> str:
        a, b = self.drones
        until = "no airframe ready" if math.isinf(self.until_s) else f"until {self.until_s:.0f} s"
        return f"drones {a} and {b} away together from {self.from_s:.0f} s ({until})"


def unvisited(
    duties: Mapping[int, Duty], pairs: Sequence[tuple[int, int]], clashes: ClashFn | None = None
) -> list[Alone]:
    """Neighbour pairs whose windows clash: the vertices they share go longer than a round."""
    judge = clashes or _window_clash(duties)
    out = []
    for a, b in pairs:
        da, db = duties.get(a), duties.get(b)
        if da is None or db is None:
            continue
        wa, wb = da.window(), db.window()
        if wa is None or wb is None or not judge(a, wa, b, wb):
            continue
        out.append(Alone((a, b), min(wa[0], wb[0]), max(wa[1], wb[1])))
    return out
