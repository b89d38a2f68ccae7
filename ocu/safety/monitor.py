"""The live monitor: pairwise separation and cross-track error of airborne drones.

Fed one position at a time (each GLOBAL_POSITION_INT of an airborne drone), it keeps

- a spatial hash: a uniform 3-D grid whose cell is at least the watch distance ``reach_m``
  (≥ the distance at which a separation alarm clears), so every pair within reach lies in the
  27 cells around either drone: an update costs O(drones nearby), never O(k);
- for every pair within reach, its current distance and the smallest distance it ever had;
- the overall all-time minimum, with its pair and time;
- each drone's cross-track error: the 3-D distance to the path of the leg its agent reports
  (``leg_from`` -> ``leg_to``, waypoint-table seqs), and corridor alarms. The leg is read in the
  table the agent reports it flies (``table_crc``: after an edit, a drone keeps the old table
  until a leg boundary, and longer where it stands on the vertex that moved); the last few
  plan versions are kept for that. Without a CRC, a drone keeps the table of the plan in force
  when its leg began.

Alarms have hysteresis: a separation alarm fires below ``separation_m`` and clears above
``separation_m·(1 + hysteresis)``; a corridor alarm fires above ``corridor_m`` and clears below
``corridor_m·(1 − hysteresis)`` for ``settle`` updates in a row (GPS noise and gusts wander
across the line: without it a drone near the edge raised and cleared an alarm every few
seconds, and the operator's log drowned). Every transition is returned as an :class:`Alarm`.
Keys are opaque ints (the service uses MAVLink system ids). Not thread-safe: one lock outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ocu.planning.plan import Plan
from ocu.planning.waypoint_table import waypoint_table
from ocu.safety.projection import Projection
from ocu.safety.route import Route, Routes

Pair = tuple[int, int]
Vec = tuple[float, float, float]

VERSIONS = 4  #: plan versions (tables) kept to judge drones that still fly an older one
_NEIGHBOURS = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]


@dataclass(frozen=True, slots=True)
class Alarm:
    """A separation (``pair``) or corridor (``key``) alarm raised or cleared."""

    kind: Literal["separation", "corridor"]
    raised: bool  #: True: it fired; False: it cleared
    value_m: float  #: the distance (separation) or cross-track error (corridor)
    limit_m: float
    at: float
    pair: Pair | None = None
    key: int | None = None
    #: why an alarm ended without the drone coming back (landed, lost, left its legs)
    ended: str | None = None


def _pair(a: int, b: int) -> Pair:
    return (a, b) if a < b else (b, a)


class Monitor:
    """Separation and corridor watch of one plan (see the module docstring)."""

    def __init__(
        self,
        plan: Plan,
        *,
        hysteresis: float = 0.1,
        watch_m: float | None = None,
        settle: int = 8,
    ):
        self.hysteresis = hysteresis
        self.settle = settle  #: updates back inside the corridor before its alarm clears
        self._watch = watch_m
        self._reset()
        self._set_plan(plan)

    def _reset(self) -> None:
        self._pos: dict[int, Vec] = {}
        self._cell_of: dict[int, tuple[int, int, int]] = {}
        self._grid: dict[tuple[int, int, int], set[int]] = {}
        self._near: dict[int, dict[int, float]] = {}
        self._pair_min: dict[Pair, float] = {}
        self._sep_alarms: dict[Pair, tuple[float, float]] = {}  #: pair -> (since, distance)
        self._xte: dict[int, float | None] = {}
        self._cor_alarms: dict[int, tuple[float, float]] = {}  #: key -> (since, error)
        self._inside: dict[int, int] = {}  #: key -> updates in a row back inside, while alarmed
        self._leg: dict[int, tuple[int | None, int | None]] = {}
        #: key -> the plan-view point its launch left from, when that was not its pad
        self._origin: dict[int, tuple[float, float]] = {}
        #: a drone's leg under the plan before an edit, and that plan's routes per cell
        self._held: dict[int, tuple[tuple[int | None, int | None], tuple[Routes, ...]]] = {}
        self.all_time: tuple[float, Pair, float] | None = None  #: (distance, pair, time)
        self.updates = 0

    # -- plan -------------------------------------------------------------------------------
    def _set_plan(self, plan: Plan) -> None:
        self.plan = plan
        self.separation_m = plan.config.separation_m
        self.corridor_m = plan.config.corridor_m
        self.sep_clear_m = self.separation_m * (1.0 + self.hysteresis)
        self.cor_clear_m = self.corridor_m * (1.0 - self.hysteresis)
        self.reach_m = max(self.sep_clear_m, self._watch or 2.0 * self.separation_m)
        self.cell_m = self.reach_m
        #: per cell: its table's routes (a drone holds only its own cell's table)
        self.routes: tuple[Routes, ...] = tuple(Routes.of(plan, c.index) for c in plan.cells)
        self.projection = Projection.fit(
            plan.frame, np.concatenate([r.points for r in self.routes])
        )
        versions = getattr(self, "_versions", {})
        for c, routes in enumerate(self.routes):
            versions[waypoint_table(plan, c).crc] = routes
        while len(versions) > VERSIONS * len(self.routes):  # each cell's last VERSIONS
            del versions[next(iter(versions))]  # the oldest
        self._versions: dict[int, Routes] = versions

    def replan(self, plan: Plan) -> None:
        """A new or edited plan. Same frame: positions and pair figures carry over, and a drone
        keeps the old table's leg until it reports another (it adopts tables at leg ends).
        Another frame (another site): everything starts afresh."""
        if plan.frame != self.plan.frame:
            self._reset()
            self._set_plan(plan)
            return
        old = self.routes
        for key, leg in self._leg.items():
            if key not in self._held:
                self._held[key] = (leg, old)
        reach = self.reach_m
        self._set_plan(plan)
        if self.reach_m != reach:  # other thresholds: rebuild the grid from the positions
            pos = dict(self._pos)
            self._grid.clear()
            self._cell_of.clear()
            for key, p in pos.items():
                self._place(key, p)

    # -- updates ----------------------------------------------------------------------------
    def update(
        self,
        key: int,
        lat: float,
        lon: float,
        alt: float,
        *,
        leg_from: int | None = None,
        leg_to: int | None = None,
        leg_rule: int | None = None,
        table_crc: int | None = None,
        cell: int = 0,
        now: float = 0.0,
    ) -> list[Alarm]:
        """One position of one airborne drone (relative altitude) of ``cell`` (whose table
        its leg's seqs are in); returns alarm transitions."""
        p = self.projection.to_enu(lat, lon, alt)
        return self.update_enu(
            key, p, leg_from=leg_from, leg_to=leg_to, leg_rule=leg_rule, table_crc=table_crc,
            cell=cell, now=now,
        )  # fmt: skip

    def update_enu(
        self,
        key: int,
        p: Vec,
        *,
        leg_from: int | None = None,
        leg_to: int | None = None,
        leg_rule: int | None = None,
        table_crc: int | None = None,
        cell: int = 0,
        now: float = 0.0,
    ) -> list[Alarm]:
        """:meth:`update` with the position already in the plan's ENU frame."""
        self.updates += 1
        out: list[Alarm] = []
        self._pos[key] = p
        self._place(key, p)
        self._separation(key, p, now, out)
        self._cross_track(key, p, (leg_from, leg_to), leg_rule, table_crc, cell, now, out)
        return out

    def launched_from(self, key: int, origin: tuple[float, float] | None) -> None:
        """Drone ``key`` launches from plan-view ENU point ``origin`` (None: from its pad): its
        takeoff and launch legs are judged from there, until its next launch."""
        if origin is None:
            self._origin.pop(key, None)
        else:
            self._origin[key] = (float(origin[0]), float(origin[1]))

    def remove(self, key: int, *, now: float = 0.0, why: str = "no longer airborne") -> list[Alarm]:
        """A drone no longer airborne (landed, disarmed, lost): its alarms end, saying ``why``
        (not "back within": it did not come back), with the last figure measured."""
        out: list[Alarm] = []
        if self._pos.pop(key, None) is None:
            return out
        cell = self._cell_of.pop(key)
        members = self._grid[cell]
        members.discard(key)
        if not members:
            del self._grid[cell]
        for other, d in self._near.pop(key, {}).items():
            self._near[other].pop(key, None)
            pair = _pair(key, other)
            if self._sep_alarms.pop(pair, None) is not None:
                out.append(
                    Alarm("separation", False, d, self.separation_m, now, pair=pair, ended=why)
                )
        last = self._xte.pop(key, None)
        self._leg.pop(key, None)
        self._held.pop(key, None)
        self._inside.pop(key, None)
        gone = self._cor_alarms.pop(key, None)
        if gone is not None:
            value = last if last is not None else gone[1]
            out.append(Alarm("corridor", False, value, self.corridor_m, now, key=key, ended=why))
        return out

    def _place(self, key: int, p: Vec) -> None:
        c = self.cell_m
        cell = (math.floor(p[0] / c), math.floor(p[1] / c), math.floor(p[2] / c))
        old = self._cell_of.get(key)
        if old == cell:
            return
        if old is not None:
            members = self._grid[old]
            members.discard(key)
            if not members:
                del self._grid[old]
        self._cell_of[key] = cell
        self._grid.setdefault(cell, set()).add(key)

    def _separation(self, key: int, p: Vec, now: float, out: list[Alarm]) -> None:
        cx, cy, cz = self._cell_of[key]
        reach = self.reach_m
        near = self._near.setdefault(key, {})
        seen: set[int] = set()
        grid, pos = self._grid, self._pos
        for dx, dy, dz in _NEIGHBOURS:
            members = grid.get((cx + dx, cy + dy, cz + dz))
            if not members:
                continue
            for other in members:
                if other == key:
                    continue
                q = pos[other]
                d = math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)
                if d > reach:
                    continue
                seen.add(other)
                near[other] = d
                self._near.setdefault(other, {})[key] = d
                pair = _pair(key, other)
                best = self._pair_min.get(pair)
                if best is None or d < best:
                    self._pair_min[pair] = d
                if self.all_time is None or d < self.all_time[0]:
                    self.all_time = (d, pair, now)
                self._separation_alarm(pair, d, now, out)
        for other in [o for o in near if o not in seen]:  # parted beyond reach
            del near[other]
            self._near[other].pop(key, None)
            q = pos[other]
            d = math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)
            self._separation_alarm(_pair(key, other), d, now, out)

    def _separation_alarm(self, pair: Pair, d: float, now: float, out: list[Alarm]) -> None:
        active = self._sep_alarms.get(pair)
        if active is None:
            if d < self.separation_m:
                self._sep_alarms[pair] = (now, d)
                out.append(Alarm("separation", True, d, self.separation_m, now, pair=pair))
        elif d > self.sep_clear_m:
            del self._sep_alarms[pair]
            out.append(Alarm("separation", False, d, self.separation_m, now, pair=pair))
        elif d < active[1]:
            self._sep_alarms[pair] = (active[0], d)

    def _cross_track(
        self,
        key: int,
        p: Vec,
        leg: tuple[int | None, int | None],
        rule: int | None,
        table_crc: int | None,
        cell: int,
        now: float,
        out: list[Alarm],
    ) -> None:
        self._leg[key] = leg
        if not 0 <= cell < len(self.routes):
            cell = 0  # a cell the plan no longer has: its drone's leg is judged as cell 0's
        routes = self.routes[cell]
        held = self._held.get(key)
        flown = self._versions.get(table_crc) if table_crc is not None else None
        if flown is not None:  # the table the agent says it flies
            routes = flown
            self._held.pop(key, None)
        elif held is not None:
            if held[0] == leg and cell < len(held[1]):
                routes = held[1][cell]
            else:
                del self._held[key]
        route: Route | None = routes.route(leg[0], leg[1], rule, self._origin.get(key))
        if route is None:
            last = self._xte.get(key)
            self._xte[key] = None
            gone = self._cor_alarms.pop(key, None)
            if gone is not None:  # an emergency land-now or return-now: no planned path
                self._inside.pop(key, None)
                why = "it left its planned legs (an emergency landing or return)"
                value = last if last is not None else gone[1]
                out.append(
                    Alarm("corridor", False, value, self.corridor_m, now, key=key, ended=why)
                )
            return
        e = route.distance(p)
        self._xte[key] = e
        active = self._cor_alarms.get(key)
        if active is None:
            if e > self.corridor_m:
                self._cor_alarms[key] = (now, e)
                out.append(Alarm("corridor", True, e, self.corridor_m, now, key=key))
        elif e < self.cor_clear_m or (self.corridor_m == 0.0 and e == 0.0):
            inside = self._inside.get(key, 0) + 1
            if inside >= self.settle:
                del self._cor_alarms[key]
                self._inside.pop(key, None)
                out.append(Alarm("corridor", False, e, self.corridor_m, now, key=key))
            else:
                self._inside[key] = inside
        else:
            self._inside.pop(key, None)  # out again (or on the line): start counting afresh
            if e > active[1]:
                self._cor_alarms[key] = (active[0], e)

    # -- figures ----------------------------------------------------------------------------
    def pairs(self) -> dict[Pair, float]:
        """Current distance of every pair within reach."""
        out: dict[Pair, float] = {}
        for a, near in self._near.items():
            for b, d in near.items():
                if a < b:
                    out[(a, b)] = d
        return out

    def current_min(self) -> tuple[float, Pair] | None:
        """The closest pair now (None: no two drones within ``reach_m``)."""
        best: tuple[float, Pair] | None = None
        for pair, d in self.pairs().items():
            if best is None or d < best[0]:
                best = (d, pair)
        return best

    def pair_min(self, a: int, b: int) -> float | None:
        """The smallest distance pair (a, b) ever had (None: never within reach)."""
        return self._pair_min.get(_pair(a, b))

    def cross_track(self) -> dict[int, float | None]:
        return dict(self._xte)

    def legs(self) -> dict[int, tuple[int | None, int | None]]:
        """The (leg_from, leg_to) each drone last reported."""
        return dict(self._leg)

    def position(self, key: int) -> Vec | None:
        return self._pos.get(key)

    def active_alarms(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for pair, (since, d) in sorted(self._sep_alarms.items()):
            cur = self._near.get(pair[0], {}).get(pair[1], d)
            out.append(
                {"kind": "separation", "pair": list(pair), "since": since, "distance_m": cur,
                 "worst_m": d, "limit_m": self.separation_m}
            )  # fmt: skip
        for key, (since, e) in sorted(self._cor_alarms.items()):
            out.append(
                {"kind": "corridor", "key": key, "since": since,
                 "cross_track_m": self._xte.get(key), "worst_m": e, "limit_m": self.corridor_m}
            )  # fmt: skip
        return out

    def summary(self, *, closest: int = 10) -> dict[str, Any]:
        """Current figures as JSON-ready data (keys as given to :meth:`update`)."""
        cur = self.current_min()
        pairs = sorted(self.pairs().items(), key=lambda kv: kv[1])[:closest]
        return {
            "separation_m": self.separation_m,
            "corridor_m": self.corridor_m,
            "reach_m": self.reach_m,
            "airborne": len(self._pos),
            "updates": self.updates,
            "projection_error_m": self.projection.max_error_m,
            "current_min": None if cur is None else {"distance_m": cur[0], "pair": list(cur[1])},
            "all_time_min": None
            if self.all_time is None
            else {
                "distance_m": self.all_time[0],
                "pair": list(self.all_time[1]),
                "at": self.all_time[2],
            },
            "closest_pairs": [
                {"pair": list(p), "distance_m": d, "min_m": self._pair_min[p]} for p, d in pairs
            ],
            "cross_track_m": {str(k): v for k, v in sorted(self._xte.items())},
            "alarms": self.active_alarms(),
        }
