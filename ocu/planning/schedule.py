"""Launch schedule (time division, Section VI-B) and the revisit gaps it produces.

Vertex j is passed low by drone j mod k and high by drone (j-1) mod k. Launched together, the two
pass it almost at the same moment, so the vertex waits nearly a whole round; staggered well,
they pass it half a round apart. The schedule picks every drone's phase on its cycle to bring
each vertex's two passes near half a round apart, then launch instants that keep drones whose
launch/landing legs conflict (closer than the requirement) from being on them at the same time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_rules import Level
from ocu.planning.cell import Cell
from ocu.planning.geodesy import FloatArray
from ocu.planning.leg import LegKind
from ocu.planning.plan import Plan
from ocu.planning.timing import leg_seconds


@dataclass(frozen=True, slots=True)
class LaunchSlot:
    drone: int  #: global drone index
    launch_s: float  #: launch instant after mission start
    access_s: float  #: takeoff + transit time to its first low waypoint
    cycle_start_s: float  #: when it reaches its first low waypoint i^1


@dataclass(frozen=True, slots=True)
class Schedule:
    """Launch order and the revisit figures of one plan."""

    slots: tuple[LaunchSlot, ...]  #: in launch order
    round_s: FloatArray  #: per drone, the time of one round of its cycle
    round_m: FloatArray  #: per drone, the 3-D length of one round
    revisit_s: FloatArray  #: per vertex (cell 0 first), the worst time between two passes
    synchronized_revisit_s: FloatArray  #: the same if every drone launched at once
    conflicts: tuple[tuple[int, int], ...]  #: drone pairs kept apart in time at launch
    drifting: bool  #: rounds differ between drones (edited plan): gaps drift over time

    @property
    def worst_revisit_s(self) -> float:
        return float(self.revisit_s.max()) if self.revisit_s.size else 0.0


CycleTimes = tuple[list[tuple[int, int]], FloatArray, float, float]


def cycle_times(cell: Cell, drone_id: int, plan: Plan) -> CycleTimes:
    """Waypoints (vertex, level) of a drone's cycle, arrival offsets from i^1, round s and m."""
    return cell_cycle_times(cell, plan, (drone_id,))[0]


def cell_cycle_times(
    cell: Cell, plan: Plan, drone_ids: tuple[int, ...] | None = None
) -> list[CycleTimes]:
    """:func:`cycle_times` of several drones of a cell (all by default), their legs timed
    together (a cell's legs come in few shapes)."""
    ids = tuple(range(cell.k)) if drone_ids is None else drone_ids
    routes = [cell.cycle(i) for i in ids]
    pts = [np.array([cell.point(w) for w in route]) for route in routes]
    nxt = [np.roll(p, -1, axis=0) for p in pts]
    secs_all = leg_seconds(np.concatenate(pts), np.concatenate(nxt), plan.config)
    out: list[CycleTimes] = []
    at = 0
    for route, p, q in zip(routes, pts, nxt, strict=True):
        secs = secs_all[at : at + len(route)]
        at += len(route)
        arrive = np.concatenate([[0.0], np.cumsum(secs)[:-1]])
        metres = np.linalg.norm(q - p, axis=1)
        out.append(
            ([(w.vertex, int(w.level)) for w in route], arrive, float(secs.sum()),
             float(metres.sum()))
        )  # fmt: skip
    return out


def _gaps(low_t: FloatArray, high_t: FloatArray, period: FloatArray) -> FloatArray:
    g = np.mod(high_t - low_t, period)
    return np.asarray(np.maximum(g, period - g), dtype=np.float64)


def launch_schedule(plan: Plan, conflicts: tuple[tuple[int, int], ...] = ()) -> Schedule:
    """The schedule of a plan; ``conflicts`` are drone pairs whose access legs conflict."""
    cfg = plan.config
    drones = plan.drones
    round_s = np.zeros(drones)
    round_m = np.zeros(drones)
    access = np.zeros(drones)
    legs = plan.legs
    acc_t = leg_seconds(legs.p0, legs.p1, cfg)
    for g in range(drones):
        mine = (legs.owner == g) & (legs.kind >= int(LegKind.TAKEOFF))
        access[g] = float(acc_t[mine].sum())
    phase = np.zeros(drones)
    revisit, sync = [], []
    drifting = False
    for cell in plan.cells:
        k, n = cell.k, cell.n
        low_at = np.zeros(n)  # arrival offset of the low visitor from its i^1
        high_at = np.zeros(n)
        for i, (route, arrive, rs, rm) in enumerate(cell_cycle_times(cell, plan)):
            round_s[cell.first_drone + i] = rs
            round_m[cell.first_drone + i] = rm
            for (v, level), t in zip(route, arrive, strict=True):
                if level == Level.LOW:
                    low_at[v] = t
                else:
                    high_at[v] = t
        periods = round_s[cell.first_drone : cell.first_drone + k]
        drifting = drifting or bool(np.ptp(periods) > 1e-6 * float(periods.max()))
        period = float(periods.mean())
        j = np.arange(n)
        low_d, high_d = j % k, (j - 1) % k
        # choose phases t_a so that high pass - low pass ~ T/2 at every vertex
        want = np.zeros(k)  # desired t_a - t_{a-1} for a = 1..k-1, and t_0 - t_{k-1} at 0
        for a in range(k):
            sel = low_d == a
            # gap_j = (t_b + high_at - t_a - low_at) with b = a-1 (or k-1): t_a - t_b = ...
            diff = np.angle(np.mean(np.exp(2j * np.pi * (high_at[sel] - low_at[sel]) / period)))
            want[a] = (diff / (2 * np.pi) * period - period / 2.0) % period
        err = float(np.sum(want)) % period
        if err > period / 2:
            err -= period
        want -= err / k
        t = np.zeros(k)
        for a in range(1, k):
            t[a] = (t[a - 1] + want[a]) % period
        phase[cell.first_drone : cell.first_drone + k] = t
        low_t = t[low_d] + low_at
        high_t = t[high_d] + high_at
        p = np.maximum(periods[low_d], periods[high_d])
        revisit.append(p if drifting else _gaps(low_t, high_t, np.full(n, period)))
        sync.append(_gaps(low_at, high_at, np.full(n, period)))
    slots = _launch_slots(phase, access, round_s, conflicts)
    return Schedule(
        slots=slots,
        round_s=round_s,
        round_m=round_m,
        revisit_s=np.concatenate(revisit),
        synchronized_revisit_s=np.concatenate(sync),
        conflicts=conflicts,
        drifting=drifting,
    )


def _launch_slots(
    phase: FloatArray,
    access: FloatArray,
    round_s: FloatArray,
    conflicts: tuple[tuple[int, int], ...],
) -> tuple[LaunchSlot, ...]:
    """Launch instants: reach i^1 at its phase; delay by whole rounds to keep conflicts apart."""
    start = phase - access
    start -= start.min()
    order = np.argsort(start, kind="stable")
    busy: dict[int, tuple[float, float]] = {}
    conflict_of: dict[int, set[int]] = {}
    for a, b in conflicts:
        conflict_of.setdefault(a, set()).add(b)
        conflict_of.setdefault(b, set()).add(a)
    slots = []
    for g in (int(x) for x in order):
        launch = float(start[g])
        for _ in range(len(order) + 1):
            clash = [
                o
                for o in conflict_of.get(g, ())
                if o in busy and busy[o][0] < launch + access[g] and launch < busy[o][1]
            ]
            if not clash:
                break
            launch += float(round_s[g])
        busy[g] = (launch, launch + float(access[g]))
        slots.append(
            LaunchSlot(
                drone=g,
                launch_s=launch,
                access_s=float(access[g]),
                cycle_start_s=launch + float(access[g]),
            )
        )
    slots.sort(key=lambda s: s.launch_s)
    return tuple(slots)
