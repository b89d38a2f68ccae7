"""Per-vertex revisit gaps and coverage after each loss, from ground truth.

A *visit* of vertex j is a pass of an airborne drone within ``radius_m`` (3-D) of one of its
two waypoints j^1 (altitude L) or j^2 (altitude H); consecutive samples in range are one visit.
In the paper every vertex is passed twice per round, once by each of its two drones, so while
both fly their cycles a vertex waits at most one round (T), and about T/2 with the staggered
launch; while one of them is down the other still passes once per round. Coverage after a loss
asks exactly that: in the round after a drone was lost, was every vertex still visited?
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ocu.planning.geodesy import FloatArray
from ocu.planning.plan import Plan
from ocu.soak.truth import Truth

Visits = dict[tuple[int, int], list[tuple[float, int]]]  #: (cell, j) -> [(sim time, sysid)]
_BLOCK = 4_000_000  # sample x airframe x waypoint distances per vectorised block


def waypoints(plan: Plan) -> tuple[FloatArray, list[tuple[int, int]]]:
    """ENU positions of every circulation waypoint, and its (cell, vertex)."""
    pts, keys = [], []
    for c in plan.cells:
        for j in range(c.n):
            pts += [c.low_point(j), c.high_point(j)]
            keys += [(c.index, j), (c.index, j)]
    return np.array(pts), keys


def visit_times(truth: Truth, plan: Plan, radius_m: float) -> Visits:
    """Per (cell, vertex): the (simulated time, sysid) of every visit, in time order."""
    wps, keys = waypoints(plan)
    s_count, a_count = truth.pos.shape[:2]
    step = max(1, _BLOCK // max(1, a_count * len(wps)))
    hits: list[np.ndarray] = []
    for s0 in range(0, s_count, step):
        p = truth.pos[s0 : s0 + step]
        d = np.linalg.norm(p[:, :, None, :] - wps[None, None, :, :], axis=-1)
        flying = truth.airborne[s0 : s0 + step] & truth.alive[s0 : s0 + step]  # no wrecks
        near = (d < radius_m) & flying[:, :, None]
        s, a, w = np.nonzero(near)
        if s.size:
            hits.append(np.column_stack([s + s0, a, w]))
    out: Visits = {key: [] for key in keys}
    if not hits:
        return out
    h = np.concatenate(hits)
    h = h[np.lexsort((h[:, 0], h[:, 2], h[:, 1]))]  # by airframe, waypoint, then sample
    new_run = np.ones(len(h), dtype=bool)
    new_run[1:] = (h[1:, 1] != h[:-1, 1]) | (h[1:, 2] != h[:-1, 2]) | (h[1:, 0] - h[:-1, 0] > 1)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], len(h)) - 1
    for i0, i1 in zip(starts.tolist(), ends.tolist(), strict=True):
        t = 0.5 * float(truth.sim[h[i0, 0]] + truth.sim[h[i1, 0]])
        out[keys[int(h[i0, 2])]].append((t, truth.sysids[int(h[i0, 1])]))
    for visits in out.values():
        visits.sort()
    return out


@dataclass
class Revisits:
    """Gap figures per vertex, against the plan's theory."""

    round_s: float  #: T: the plan's round (the slowest drone's)
    staggered_s: float  #: the plan's worst revisit with its staggered launch (~T/2 + T/2k)
    radius_m: float
    per_vertex: dict[tuple[int, int], dict[str, float | int | None]] = field(default_factory=dict)
    #: worst gap while every drone of the plan was airborne (None: no gap was: a rotation's
    #: drones land at their slots, so the whole fleet may never be up at once)
    worst_full_fleet_s: float | None = None
    worst_s: float = 0.0
    never_visited: list[tuple[int, int]] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        return {
            "theory_round_s": round(self.round_s, 1),
            "theory_staggered_worst_s": round(self.staggered_s, 1),
            "visit_radius_m": self.radius_m,
            "worst_gap_s": round(self.worst_s, 1),
            "worst_gap_full_fleet_s": _rounded(self.worst_full_fleet_s, 1),
            "worst_full_fleet_over_round": None
            if self.worst_full_fleet_s is None or not self.round_s
            else round(self.worst_full_fleet_s / self.round_s, 3),
            "never_visited": [f"{c}:{j}" for c, j in self.never_visited],
            "per_vertex": {f"{c}:{j}": v for (c, j), v in sorted(self.per_vertex.items())},
        }


def revisit_gaps(
    visits: Visits,
    truth: Truth,
    *,
    drones: int,
    round_s: float,
    staggered_s: float,
    radius_m: float,
) -> Revisits:
    """Gaps between consecutive visits of each vertex; 'full fleet' gaps are those during which
    at least ``drones`` airframes were airborne throughout (nobody lost or recharging)."""
    out = Revisits(round_s=round_s, staggered_s=staggered_s, radius_m=radius_m)
    flying = (truth.airborne & truth.alive).sum(axis=1)
    for key, vs in visits.items():
        times = np.array([t for t, _ in vs])
        if times.size == 0:
            out.never_visited.append(key)
            out.per_vertex[key] = {"visits": 0}
            continue
        gaps = np.diff(times)
        full = []
        for t0, g in zip(times[:-1].tolist(), gaps.tolist(), strict=True):
            s0, s1 = np.searchsorted(truth.sim, [t0, t0 + g])
            if s1 > s0 and int(flying[s0:s1].min()) >= drones:
                full.append(g)
        worst = float(gaps.max()) if gaps.size else 0.0
        worst_full = max(full, default=None)
        out.per_vertex[key] = {
            "visits": int(times.size),
            "median_gap_s": round(float(np.median(gaps)), 1) if gaps.size else 0.0,
            "worst_gap_s": round(worst, 1),
            "worst_gap_full_fleet_s": _rounded(worst_full, 1),
            "visitors": len({s for _, s in vs}),
        }
        out.worst_s = max(out.worst_s, worst)
        if worst_full is not None:
            out.worst_full_fleet_s = max(out.worst_full_fleet_s or 0.0, worst_full)
    return out


def _rounded(x: float | None, digits: int) -> float | None:
    return None if x is None else round(x, digits)


def coverage_after(visits: Visits, at_s: float, window_s: float) -> list[tuple[int, int]]:
    """Vertices nobody visited within ``window_s`` simulated seconds after ``at_s``."""
    return [
        key
        for key, vs in sorted(visits.items())
        if not any(at_s <= t <= at_s + window_s for t, _ in vs)
    ]


def visitors(plan: Plan, cell: int, j: int) -> tuple[int, int]:
    """The two drones (global indices) that pass vertex j of a cell: low by j mod k, high by
    (j - 1) mod k."""
    c = plan.cells[cell]
    return c.first_drone + j % c.k, c.first_drone + (j - 1) % c.k


def flew_throughout(truth: Truth, sysid: int, t0: float, t1: float) -> bool:
    """Was airframe ``sysid`` airborne (and alive) for all but 2 % of [t0, t1]?"""
    if sysid not in truth.sysids:
        return False
    sel = (truth.sim >= t0) & (truth.sim <= t1)
    a = truth.column(sysid)
    up = truth.airborne[sel, a] & truth.alive[sel, a]
    return bool(up.size) and float(up.mean()) >= 0.98


def bound_airframe(replacements: list[dict[str, Any]], drone: int, at: float) -> int:
    """The airframe flying ``drone`` at recording time ``at``: the stand-in binds drone d to
    airframe d + 1, and each replacement (``{"sim_s", "drone", "sysid"}``) rebinds one."""
    sysid = drone + 1
    for r in replacements:
        if r["drone"] == drone and r["sim_s"] <= at:
            sysid = int(r["sysid"])
    return sysid


def coverage_after_loss(
    plan: Plan,
    round_s: float,
    replacements: list[dict[str, Any]],
    truth: Truth,
    visits: Visits,
    loss: dict[str, Any],
) -> dict[str, Any]:
    """Coverage in the 1.25 rounds after a loss (``{"sim_s", ...}``). A vertex nobody visited
    is a failure if one of its two drones flew throughout; if both were down (lost, or
    recharging at the site) the method itself leaves it uncovered, and that is told apart."""
    t0 = float(loss["sim_s"])
    window = 1.25 * round_s
    t1 = t0 + window
    failed: list[str] = []
    both_down: list[str] = []
    for c, j in coverage_after(visits, t0, window):
        flew = [
            flew_throughout(truth, bound_airframe(replacements, d, t), t0, t1)
            for d in visitors(plan, c, j)
            for t in (t0, t1)
        ]
        (failed if any(flew) else both_down).append(f"{c}:{j}")
    return {
        **loss,
        "window_s": round(window, 1),
        "judged": t1 <= truth.sim[-1],
        "missed_while_a_visitor_flew": failed,
        "missed_with_both_visitors_down": both_down,
    }


@dataclass(frozen=True, slots=True)
class Steady:
    """Revisit gaps once the whole swarm was first on its cycles, to the end of the run:
    what the recharge rotation keeps (recharges, swaps and losses included)."""

    from_s: float
    until_s: float
    round_s: float
    worst_s: float
    worst_vertex: str
    rounds_unvisited: int  #: (vertex, round flown from ``from_s``) with no visit
    worst_full_fleet_s: float | None = None  #: of the gaps during which every drone was airborne
    #: the round as flown (median time between an airframe's passes over a vertex; wind makes
    #: it longer than the plan's): a vertex whose other drone is away waits one of these
    flown_round_s: float | None = None

    def as_dict(self) -> dict[str, object]:
        flown = self.flown_round_s
        return {
            "from_sim_s": round(self.from_s, 1), "until_sim_s": round(self.until_s, 1),
            "worst_gap_s": round(self.worst_s, 1), "worst_vertex": self.worst_vertex,
            "worst_over_round": round(self.worst_s / self.round_s, 3) if self.round_s else None,
            "rounds_unvisited": self.rounds_unvisited,
            "worst_gap_full_fleet_s": _rounded(self.worst_full_fleet_s, 1),
            "flown_round_s": _rounded(flown, 1),
            "worst_over_flown_round": None if not flown else round(self.worst_s / flown, 3),
        }  # fmt: skip


def steady_gaps(
    visits: Visits, truth: Truth, *, drones: int, from_s: float, until_s: float, round_s: float
) -> Steady:
    """The worst gap between visits (the edges of the span count as visits: a vertex nobody
    visits after ``from_s`` waits the whole span), the worst of those during which ``drones``
    airframes flew throughout (the staggered schedule's own figure), and rounds without a
    visit: rounds as flown (on the plan's, 0.6 % shorter in wind, a vertex visited once every
    round flown counted a dozen rounds unvisited over the 8-hour soak)."""
    worst, where, empty = 0.0, "", 0
    full: float | None = None
    flying = (truth.airborne & truth.alive).sum(axis=1)
    laps: list[float] = []  # an airframe's consecutive passes over one vertex, a round apart
    spans: dict[tuple[int, int], FloatArray] = {}  #: vertex -> its visit times
    for key, vs in visits.items():
        mine = [(x, s) for x, s in vs if from_s <= x <= until_s]
        last: dict[int, float] = {}
        for x, s in mine:
            if s in last and 0.5 * round_s < x - last[s] < 1.5 * round_s:
                laps.append(x - last[s])
            last[s] = x
        spans[key] = np.array([x for x, _ in mine])
    flown = float(np.median(laps)) if laps else None
    lap = flown or round_s
    rounds = np.arange(from_s, until_s - lap, lap)
    for (c, j), t in spans.items():
        edges = np.concatenate([[from_s], t, [until_s]])
        gaps = np.diff(edges)
        g = float(gaps.max())
        if g > worst:
            worst, where = g, f"{c}:{j}"
        for t0, gap in zip(t[:-1].tolist(), gaps[1:-1].tolist(), strict=True):
            if full is not None and gap <= full:
                continue
            s0, s1 = np.searchsorted(truth.sim, [t0, t0 + gap])
            if s1 > s0 and int(flying[s0:s1].min()) >= drones:
                full = gap
        if rounds.size:
            i = np.searchsorted(t, rounds)
            empty += (
                int(np.sum((i >= t.size) | (t[np.minimum(i, max(t.size - 1, 0))] >= rounds + lap)))
                if t.size
                else int(rounds.size)
            )
    return Steady(from_s, until_s, round_s, worst, where, empty, full, flown)
