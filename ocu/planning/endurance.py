"""Endurance: how many rounds a sortie flies, and what continuous coverage asks of the ground.

A sortie is one airframe's flight on one swarm ID: the launch to i^1, as many rounds as the
onboard energy rule allows (``firmware_rules._energy``: another round at i^1 only while the
battery holds margin x round + way back + reserve), the way back and the landing. Figures here
are fractions of one battery drawn at a steady power: a forecast for the ground crew; in flight
each drone decides from what its battery really used.

The advisor (:func:`advise_spares`) flies the rotation (:mod:`ocu.planning.rotation`) on
simulated time: launches on the plan's schedule, every sortie ending where the energy rule or
the stagger ends it, a charged airframe taking the ID over one round later when one is ready,
every landed airframe charging for its used share of ``charge_s``. From the passes it records
it reports each vertex's worst revisit gap, for every number of spares up to the first that
keeps every gap within ``1.1 x`` the round, and how many chargers were busy at once.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from firmware_rules import EnergyLog, EnergyPolicy, LegShape, estimate
from ocu.planning.cell import Cell
from ocu.planning.leg import LegKind
from ocu.planning.plan import Plan
from ocu.planning.rotation import (
    LATE_SHARE,
    ROUNDS_EPS,
    Duty,
    Pattern,
    SharedPasses,
    departure_s,
    neighbours,
    pattern,
    retire_now,
)
from ocu.planning.schedule import Schedule, cell_cycle_times, launch_schedule
from ocu.planning.timing import leg_seconds

GAP_TARGET = 1.1  #: continuous coverage: every revisit gap within this many rounds
ADVISE_HOURS = 8.0  #: how long the advisor flies the rotation
MAX_PERIOD = 24  #: the longest rotation period planned (rounds): longer sorties fly 23
CHARGED = 0.95  #: the share of a full battery at which an airframe flies again


@dataclass(frozen=True, slots=True)
class Sortie:
    """What one airframe flies on one drone's ID from a full battery (fractions of it)."""

    rounds: int  #: rounds flown before the energy rule brings it home (0: cannot fly one)
    round_cost: float
    first_need: float  #: what the first round needs at i^1 (on the agent's prior)
    out_cost: float  #: launch to i^1
    back_cost: float  #: i^1 to its pad, landed
    need: float  #: what another round needs at i^1 once one is flown (margin x round + back
    #: + reserve)
    air_s: float  #: launch to landing

    @property
    def used(self) -> float:
        return self.out_cost + self.rounds * self.round_cost + self.back_cost

    @property
    def launch_need(self) -> float:
        """What a launch needs to fly its first round: out and the need at i^1."""
        return self.out_cost + self.first_need


def access_seconds(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """Per drone: launch (pad to i^1) and landing (i^1 to pad) flying times."""
    legs = plan.legs
    mine = legs.kind >= int(LegKind.TAKEOFF)
    up = leg_seconds(legs.p0, legs.p1, plan.config)
    down = leg_seconds(legs.p1, legs.p0, plan.config)
    out = np.bincount(legs.owner[mine], weights=up[mine], minlength=plan.drones)
    back = np.bincount(legs.owner[mine], weights=down[mine], minlength=plan.drones)
    return out, back


@dataclass(frozen=True, slots=True)
class Shapes:
    """One drone's legs as its agent costs them (``firmware_rules._energy``)."""

    round: tuple[LegShape, ...]
    back: tuple[LegShape, ...]  #: level home above the pad, then down
    climb_m: float  #: the takeoff
    transit_m: float
    transit_s: float
    round_s: float
    out_s: float
    back_s: float


def _shape(p0: np.ndarray, p1: np.ndarray, seconds: float) -> LegShape:
    dz = float(p1[2] - p0[2])
    return LegShape(float(np.hypot(*(p1[:2] - p0[:2]))), max(dz, 0.0), max(-dz, 0.0), seconds)


def shapes(
    plan: Plan, drone: int, schedule: Schedule,
    access: tuple[np.ndarray, np.ndarray] | None = None,
) -> Shapes:  # fmt: skip
    """Drone ``drone``'s legs (``access``: :func:`access_seconds` of the plan, if made)."""
    legs, cfg = plan.legs, plan.config
    mine = legs.owner == drone
    cell, i = plan.cell_of(drone)
    route = cell.cycle(i)
    pts = np.array([cell.point(w) for w in route])
    nxt = np.roll(pts, -1, axis=0)
    secs = leg_seconds(pts, nxt, cfg)
    take = np.flatnonzero(mine & (legs.kind == int(LegKind.TAKEOFF)))
    tran = np.flatnonzero(mine & (legs.kind == int(LegKind.TRANSIT)))
    climb = float(sum(legs.p1[j][2] - legs.p0[j][2] for j in take))
    t_m = float(sum(np.hypot(*(legs.p1[j][:2] - legs.p0[j][:2])) for j in tran))
    t_s = float(sum(leg_seconds(legs.p0[j], legs.p1[j], cfg) for j in tran))
    back = (LegShape(t_m, 0.0, 0.0, t_s), LegShape(0.0, 0.0, climb))
    out_s, back_s = access if access is not None else access_seconds(plan)
    return Shapes(
        tuple(_shape(a, b, float(t)) for a, b, t in zip(pts, nxt, secs, strict=True)), back,
        climb, t_m, t_s, float(schedule.round_s[drone]), float(out_s[drone]),
        float(back_s[drone]),
    )  # fmt: skip


def sortie(
    legs: Shapes, *, battery_wh: float, power_w: float, climb_power_w: float,
    climb_speed_mps: float, policy: EnergyPolicy = EnergyPolicy(),  # noqa: B008 - frozen
) -> Sortie:  # fmt: skip
    """The sortie of one airframe drawing ``power_w`` flying level (``climb_power_w``
    climbing) from ``battery_wh``. Its first decision at i^1 is the agent's, on its prior (the
    transit's power x ``CRUISE_POWER``, the takeoff's cost per metre of climb, per leg the
    larger); later ones on the round it flew."""
    wh = 3600.0 * battery_wh
    power, climb_rate = power_w / wh, climb_power_w / climb_speed_mps / wh
    log = EnergyLog(
        start=0.0, climbed=0.0, climb_rate=climb_rate,
        level_rate=power * legs.transit_s / legs.transit_m if legs.transit_m else climb_rate,
        level_power=power, home=0.0,
    )  # fmt: skip
    prior = estimate(log, policy, round_legs=legs.round, back_legs=legs.back)
    assert prior is not None
    # flown: level power throughout, and the climb's surplus while climbing at the climb speed
    surplus = max(climb_power_w - power_w, 0.0) / climb_speed_mps / wh
    rnd = legs.round_s * power + sum(x.up for x in legs.round) * surplus
    out = legs.climb_m * climb_rate + legs.transit_s * power
    back = legs.back_s * power
    need = policy.round_margin * rnd + prior.back + policy.reserve
    have = 1.0 - out
    rounds = 0 if have < prior.need else math.floor((have - need) / rnd) + 1
    return Sortie(
        rounds, rnd, prior.need, out, back, need, legs.out_s + rounds * legs.round_s + legs.back_s
    )


@dataclass(frozen=True, slots=True)
class Outcome:
    """The rotation flown with ``spares`` spare airframes."""

    spares: int
    worst_gap_s: float  #: worst revisit gap of any vertex after the first round
    worst_vertex: tuple[int, int]  #: (cell, vertex) of it
    chargers: int  #: airframes charging at once, at most
    swaps: int  #: sorties flown after the first ones
    early: int  #: sorties the stagger ended before the energy rule would have
    unvisited_rounds: int  #: (vertex, round of the schedule) with no visit
    late: int = 0  #: launches that left behind their phases (see ``fly_rotation.ready_at``)
    latest_s: float = 0.0  #: ... the most behind of them
    drift_s: float = 0.0  #: the farthest any pass at i^1 fell from its drone's phase


@dataclass(frozen=True, slots=True)
class SparesAdvice:
    round_s: float
    hours: float
    sorties: tuple[Sortie, ...]  #: per airframe, first the drones' then the spares'
    outcomes: tuple[Outcome, ...]  #: by spares, 0 up to the advised count (or the last tried)
    #: fewest spares keeping every gap within GAP_TARGET rounds with every launch on its
    #: phase: in flight, the late rule (up to LATE_SHARE of a round) is their margin
    advised: int | None
    staggered_s: float  #: the schedule's worst revisit gap, every drone up
    unfit: tuple[int, ...] = ()  #: airframes that cannot fly one round with the reserve
    cells: int = 1  #: many cells: the figures are one cell's, its spares its own

    def outcome(self, spares: int) -> Outcome | None:
        return next((o for o in self.outcomes if o.spares == spares), None)

    def words(self) -> str:
        if self.unfit:
            s = self.sorties[self.unfit[0]]
            return (
                f"{len(self.unfit)} airframe(s) cannot fly one round: a round with the reserve "
                f"needs {s.launch_need:.0%} of a battery (launch {s.out_cost:.0%}, then "
                f"{s.need:.0%} at i^1): fit bigger batteries or fly a shorter round"
            )
        t = self.round_s
        rounds = sorted({s.rounds for s in self.sorties})
        head = (
            f"a sortie flies {rounds[0]}-{rounds[-1]} rounds of {t:.0f} s; staggered, every "
            f"vertex is revisited within {self.staggered_s:.0f} s"
        )
        if self.advised is None:
            worst = self.outcomes[-1]
            return (
                f"{head}; even with {worst.spares} spares a vertex waits "
                f"{worst.worst_gap_s:.0f} s ({worst.worst_gap_s / t:.2f} rounds): sorties are "
                "too short for neighbours to take turns (fit bigger batteries)"
            )
        best = self.outcome(self.advised)
        assert best is not None
        fewer = [
            f"{o.spares}: {o.worst_gap_s:.0f} s ({o.worst_gap_s / t:.2f} rounds"
            + (f"; {o.late} launches late, up to {o.latest_s:.0f} s)" if o.late else ")")
            for o in sorted(self.outcomes, key=lambda o: -o.spares)
            if o.spares < self.advised
        ][:4]
        less = f"; with fewer spares the worst gap is {', '.join(fewer)}" if fewer else ""
        per = f" per cell (cell 0 flown; {self.cells} cells alike)" if self.cells > 1 else ""
        return (
            f"{head}; {self.advised} spare airframe(s) and {best.chargers} charger(s){per} "
            f"keep every gap within {best.worst_gap_s:.0f} s ({best.worst_gap_s / t:.2f} "
            f"rounds) over {self.hours:g} h, every launch on its phase{less}"
        )


@dataclass
class _Airframe:
    have: float = 1.0  #: at its last i^1 pass (flying) or now (on the ground)
    ready_s: float = 0.0  #: when it holds CHARGED again (on the ground)
    slot: int | None = None  #: the drone it flies or is to fly
    charging_until: float = 0.0


@dataclass
class _Slot:
    airframe: int
    next_pass: float
    told: bool = False
    flying: bool = True
    back_s: float | None = None
    depart_s: float | None = None
    passes: list[float] = field(default_factory=list)  #: i^1 passes it flew a round from
    ends: list[float] = field(default_factory=list)  #: i^1 passes it left its cycle at
    lag: float = 0.0  #: seconds its passes run behind its phase (a launch that left late)


def shared_passes(plan: Plan, schedule: Schedule) -> dict[int, SharedPasses]:
    """Per cell, the passes its neighbours make over the vertices they share (see
    :class:`~ocu.planning.rotation.SharedPasses`). Vertex j is passed high by a = (j - 1) mod k
    and low by b = j mod k."""
    return {cell.index: cell_shared_passes(plan, schedule, cell.index) for cell in plan.cells}


def cell_shared_passes(plan: Plan, schedule: Schedule, cell_index: int) -> SharedPasses:
    """One cell's :func:`shared_passes`."""
    cell = plan.cells[cell_index]
    at: list[dict[tuple[int, int], float]] = []
    for route, arrive, _, _ in cell_cycle_times(cell, plan):
        at.append({w: float(t) for w, t in zip(route, arrive, strict=True)})
    offsets: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for j in range(cell.n):
        a, b = (j - 1) % cell.k, j % cell.k
        key = (cell.first_drone + a, cell.first_drone + b)
        offsets.setdefault(key, []).append((at[a][(j, 2)], at[b][(j, 1)]))
    return SharedPasses(float(schedule.round_s[cell.first_drone]), offsets)


def cell_pattern(
    plan: Plan, schedule: Schedule, cell_index: int, longest: int,
    judge: SharedPasses | None = None,
) -> Pattern | None:  # fmt: skip
    """The rotation pattern for one cell whose sorties fly at least ``longest`` rounds: the
    longest period (``longest`` + 1 rounds, or fewer) whose slots keep neighbours apart
    (``judge``: the cell's shared passes, when already known)."""
    cell = plan.cells[cell_index]
    if judge is None:
        judge = cell_shared_passes(plan, schedule, cell_index)
    t = judge.round_s
    start = {s.drone: s.cycle_start_s for s in schedule.slots}

    def offsets(a: int, b: int) -> list[float]:
        return [
            (start[b] + (y if y > 0.0 else t)) - (start[a] + (x if x > 0.0 else t))
            for x, y in judge.offsets.get((a, b), ())
        ]

    ring = [cell.first_drone + i for i in range(cell.k)]
    for period in range(min(longest, MAX_PERIOD - 1) + 1, 1, -1):
        got = pattern(period, ring, t, offsets)
        if got is not None:
            return got
    return None


def pass_index(schedule: Schedule) -> dict[int, tuple[float, float]]:
    """Per drone (its first pass on the schedule, its round): a pass's index is the rounds
    since its first."""
    return {s.drone: (s.cycle_start_s, float(schedule.round_s[s.drone])) for s in schedule.slots}


def fly_rotation(
    plan: Plan, sorties: Sequence[Sortie], *, spares: int, hours: float, charge_s: float,
    schedule: Schedule | None = None, only_cell: int | None = None,
) -> Outcome:  # fmt: skip
    """Fly the rotation for ``hours`` with airframes ``sorties[:drones + spares]`` (the
    spares' from index ``drones`` on); ``only_cell``: that cell's drones alone, with its
    spares."""
    sch = schedule or launch_schedule(plan)
    drones = plan.drones
    t_round = sch.round_s
    out_s, back_s = access_seconds(plan)
    end = hours * 3600.0
    mine = [c for c in plan.cells if only_cell is None or c.index == only_cell]
    members = {c.first_drone + i for c in mine for i in range(c.k)}
    frames = {g: _Airframe() for g in sorted(members)}
    frames |= {drones + i: _Airframe() for i in range(spares)}
    slots: dict[int, _Slot] = {}
    heap: list[tuple[float, int]] = []
    for first in sch.slots:
        g = first.drone
        if g not in members:
            continue
        frames[g].slot = g
        frames[g].have = 1.0 - sorties[g].out_cost
        slots[g] = _Slot(g, first.cycle_start_s)
        heapq.heappush(heap, (first.cycle_start_s, g))
    cell_of = {d: plan.cell_of(d)[0] for d in members}
    judges = shared_passes(plan, sch)
    longest = max(1, min(sorties[i].rounds for i in frames))
    origin = pass_index(sch)

    def index(d: int, at: float) -> int:
        return round((at - origin[d][0]) / origin[d][1])

    rotas = {
        c.index: (p, index)
        for c in mine
        if (p := cell_pattern(plan, sch, c.index, longest)) is not None
    }

    def ring(d: int) -> tuple[int, int]:
        c = cell_of[d]
        return neighbours(c.first_drone, c.k, d)

    def ready_at(d: int, after: float) -> tuple[float, int, float] | None:
        """The first pass (after ``after``) some free airframe can fly d's ID from, it, and
        how far behind d's phase that pass is: as the OCU times it (Phases.next_launch), a
        launch found at most LATE_SHARE of a round past its phase's instant leaves at once,
        and the next is timed on the phase again."""
        best: tuple[float, int, float] | None = None
        t = float(t_round[d])
        phase = after - slots[d].lag
        for i, f in frames.items():
            if f.slot is not None:
                continue
            x = (f.ready_s + out_s[d] - phase) / t
            m = max(1, math.ceil(x - ROUNDS_EPS))
            at, behind = phase + m * t, 0.0
            if m >= 2 and x - (m - 1) <= LATE_SHARE:
                behind = (x - (m - 1)) * t
                at = phase + (m - 1) * t + behind
            if best is None or at < best[0]:
                best = (at, i, behind)
        return best

    def away(duty: Duty, at: float) -> float:
        got = ready_at(duty.drone, at)
        return math.inf if got is None else got[0] - at

    swaps = early = late = 0
    latest = 0.0
    charging: list[tuple[float, float]] = []
    while heap:
        t, d = heapq.heappop(heap)
        if t > end:
            break
        sl = slots[d]
        f = frames[sl.airframe]
        s = sorties[sl.airframe]
        if not sl.flying:  # a new airframe reaches i^1: its round starts
            sl.flying, sl.back_s, sl.depart_s = True, None, None
        leave = sl.told or f.have < s.need
        if leave:
            sl.ends.append(t)
            early += int(sl.told and f.have >= s.need)
            landed = t + float(back_s[d])
            f.have -= s.back_cost
            f.charging_until = landed + (1.0 - f.have) * charge_s
            f.ready_s = landed + max(CHARGED - f.have, 0.0) * charge_s
            charging.append((landed, f.charging_until))
            f.slot = None
            sl.flying, sl.told, sl.depart_s = False, False, t
            got = ready_at(d, t)
            if got is None:
                sl.back_s = math.inf
                continue
            at, i, sl.lag = got
            swaps += 1
            late += int(sl.lag > 0.0)
            latest = max(latest, float(sl.lag))
            frames[i].slot = d
            frames[i].have = 1.0 - sorties[i].out_cost
            sl.airframe, sl.back_s = i, at
            heapq.heappush(heap, (at, d))
            continue
        sl.passes.append(t)
        f.have -= s.round_cost
        sl.next_pass = t + float(t_round[d])
        heapq.heappush(heap, (sl.next_pass, d))
        # the stagger, as the OCU runs it at every pass
        cell = cell_of[d]
        duties = {}
        for g in range(cell.first_drone, cell.first_drone + cell.k):
            o = slots[g]
            og = sorties[o.airframe]
            tg = float(t_round[g])
            if o.flying:  # its airframe's ``have`` is what it will hold at its next pass
                dep = o.next_pass if o.told else departure_s(
                    now_s=o.next_pass, next_pass_s=o.next_pass, round_s=tg,
                    left=frames[o.airframe].have, round_cost=og.round_cost, need=og.need,
                )  # fmt: skip
                duties[g] = Duty(g, tg, dep, None, o.next_pass, o.told)
            else:
                duties[g] = Duty(g, tg, o.depart_s, o.back_s)
        rota = rotas.get(cell.index)
        for g in retire_now(duties, ring, away_s=away, clashes=judges[cell.index], rota=rota):
            slots[g].told = True
    gaps = _gaps(plan, sch, slots, end, mine)
    worst = max(gaps, key=lambda x: x[0])
    busy = max((sum(1 for a, b in charging if a <= x < b) for x, _ in charging), default=0)
    unvisited = sum(g[2] for g in gaps)
    drift = 0.0
    for d, sl in slots.items():
        start, period = origin[d]
        off = (np.asarray(sl.passes) - start) / period
        if off.size:
            drift = max(drift, float(np.max(np.abs(off - np.round(off)))) * period)
    return Outcome(spares, worst[0], worst[1], busy, swaps, early, unvisited, late, latest, drift)


def _gaps(
    plan: Plan, sch: Schedule, slots: dict[int, _Slot], end: float, cells: Sequence[Cell]
) -> list[tuple[float, tuple[int, int], int]]:
    """Per vertex: worst gap between visits, its key, rounds of the schedule without one."""
    out = []
    start = max(s.cycle_start_s for s in sch.slots) + float(sch.round_s.max())
    for cell in cells:
        times: list[list[float]] = [[] for _ in range(cell.n)]
        for i, (route, arrive, _, _) in enumerate(cell_cycle_times(cell, plan)):
            g = cell.first_drone + i
            passes = np.array(slots[g].passes)
            for (v, _level), off in zip(route, arrive, strict=True):
                times[v].extend(float(x) for x in passes + off if x <= end)
            times[route[0][0]].extend(x for x in slots[g].ends if x <= end)
        t = float(sch.round_s[cell.first_drone])
        for v, ts in enumerate(times):
            seen = np.array(sorted(x for x in ts if x >= start))
            if seen.size < 2:
                out.append((end - start, (cell.index, v), int((end - start) // t)))
                continue
            edges = np.concatenate([[start], seen, [end]])
            gaps = np.diff(edges)
            rounds = np.arange(start, end - t, t)
            idx = np.minimum(np.searchsorted(seen, rounds), seen.size - 1)
            empty = int(np.sum(seen[idx] < rounds) + np.sum(seen[idx] >= rounds + t))
            out.append((float(gaps[1:-1].max()), (cell.index, v), empty))
    return out


def advise_spares(
    plan: Plan, *, batteries_wh: Sequence[float] | None = None, hours: float = ADVISE_HOURS,
    spares_from: int = 0, spares_max: int | None = None,
) -> SparesAdvice:  # fmt: skip
    """Fly the rotation with 0, 1, ... spares until every gap keeps within GAP_TARGET rounds.
    ``batteries_wh`` per airframe (drones first, then spares; default the config's)."""
    cfg = plan.config.airframe
    sch = launch_schedule(plan)
    t = float(sch.round_s.max())
    per = plan.cells[0].k if len(plan.cells) > 1 else plan.drones
    top = spares_max if spares_max is not None else max(2 * per, 4)
    cap = list(batteries_wh) if batteries_wh is not None else []
    cap += [cfg.battery_wh] * (plan.drones + top - len(cap))
    access = access_seconds(plan)
    shaped = [shapes(plan, g, sch, access) for g in range(plan.drones)]
    sorties = tuple(
        sortie(
            shaped[min(i, plan.drones - 1)],
            battery_wh=cap[i],
            power_w=cfg.power_w,
            climb_power_w=cfg.climb_power_w,
            climb_speed_mps=plan.config.climb_speed_mps,
        )
        for i in range(len(cap))
    )
    unfit = tuple(i for i, s in enumerate(sorties) if s.rounds == 0)
    tried: dict[int, Outcome] = {}
    advised = None

    one = 0 if len(plan.cells) > 1 else None  # many cells fly alike: one, with its own spares

    def fly(spares: int) -> Outcome:
        if spares not in tried:
            tried[spares] = fly_rotation(
                plan, sorties, spares=spares, hours=hours, charge_s=cfg.charge_s, schedule=sch,
                only_cell=one,
            )  # fmt: skip
        return tried[spares]

    def ok(spares: int) -> bool:
        # (and no launch late: the replay's figures are seconds from flight's, and a swap
        # that finds its airframe charged on the edge in flight leaves late; advised on the
        # edge, the 8-hour soak's swaps were late by up to 126 s)
        got = fly(spares)
        return got.worst_gap_s <= GAP_TARGET * t and got.late == 0

    if not any(i < plan.drones + spares_from for i in unfit):
        # doubling, then bisection: the gap falls (not strictly) as spares are added
        lo, hi = spares_from, spares_from
        step = 1
        while not ok(hi) and hi < top:
            lo, hi = hi, min(top, hi + step)
            step *= 2
        if ok(hi):
            while hi - lo > 1:
                mid = (lo + hi) // 2
                lo, hi = (lo, mid) if ok(mid) else (mid, hi)
            advised = hi if ok(hi) else None
            if advised is not None and advised - 1 >= spares_from:
                fly(advised - 1)  # what one spare fewer leaves
    outcomes = tuple(tried[k] for k in sorted(tried))
    return SparesAdvice(
        t,
        hours,
        sorties,
        outcomes,
        advised,
        sch.worst_revisit_s,
        tuple(i for i in unfit if i < plan.drones + (advised or 0)),
        cells=len(plan.cells),
    )


def rotation_json(a: SparesAdvice) -> dict[str, object]:
    """The advice as the API and ``ocu plan --advise --json`` give it (seconds: mission)."""
    rounds = [s.rounds for s in a.sorties]
    return {
        "words": a.words(),
        "round_s": round(a.round_s, 1),
        "hours": a.hours,
        "staggered_worst_gap_s": round(a.staggered_s, 1),
        "sortie_rounds": {"min": min(rounds), "max": max(rounds)},
        "advised_spares": a.advised,
        "chargers": None if a.advised is None else getattr(a.outcome(a.advised), "chargers", None),
        "unfit_airframes": list(a.unfit),
        "by_spares": [
            {"spares": o.spares, "worst_gap_s": round(o.worst_gap_s, 1),
             "worst_over_round": round(o.worst_gap_s / a.round_s, 3), "chargers": o.chargers,
             "rounds_unvisited": o.unvisited_rounds, "late_launches": o.late,
             "latest_s": round(o.latest_s, 1)}
            for o in a.outcomes
        ],
    }  # fmt: skip
