"""The live monitor: pairwise separation and cross-track error of airborne drones.

Fed one position at a time (each GLOBAL_POSITION_INT of an airborne drone), it keeps

- a spatial hash: a uniform 3-D grid whose cell is at least the watch distance ``reach_m``
  (≥ the distance at which a separation alarm clears) and the search reach of a widened check
  (below), so every pair within reach lies in the 27 cells around either drone: an update
  costs O(drones nearby), never O(k);
- for every pair within reach, its current distance and the smallest distance it ever had;
- the overall all-time minimum, with its pair and time;
- each drone's cross-track error: the 3-D distance to the path of the leg its agent reports
  (``leg_from`` -> ``leg_to``, waypoint-table seqs), and corridor alarms. The leg is read in the
  table the agent reports it flies (``table_crc``: after an edit, a drone keeps the old table
  until a leg boundary, and longer where it stands on the vertex that moved); the last few
  plan versions are kept for that. Without a CRC, a drone keeps the table of the plan in force
  when its leg began.

Positions are not all current: over a telemetry radio each drone is heard at 2-4 Hz, so when
one drone's fresh position is checked against another's last, that one may be half a second old
and the drone may have flown up to ``v·age`` metres since. So the monitor keeps, per drone, when
it was last heard (the ``now`` given to :meth:`Monitor.update`, service clock: wall seconds) and
a speed bound: the larger of its reported velocity's magnitude and the plan's fastest flight
(``hypot(cruise, max(climb, descent))``: a leg climbing at the climb rate while cruising, faster
than the cruise speed alone), in metres per *mission* second; one wall second is ``time_scale``
mission seconds (the stand-in flies sped up). A separation check of drone A (just heard) against
B widens by what B could have flown, ``w = speed_B · time_scale · (now − heard_B)``, and the
alarm judges the worst case ``max(0, d − w)``; the figures (:meth:`Monitor.pairs`, minima) stay
the measured distances. The age used for widening is capped at ``max_stale_s`` mission seconds
(a drone unheard for longer is a link problem the fleet's lost-airframe watch reports; widening
by hundreds of metres would alarm every drone near it): beyond it, the check is widened by the
cap only and is no longer a bound. That cap bounds the widening of a drone flying at most
``FAST_MARGIN`` times the plan's speed, so the grid's cell is the search reach ``cell_m =
max(reach_m, separation_m + FAST_MARGIN·speed·max_stale_s)``; the few drones reported faster
than that are checked by every update (a short list), so no alarm is missed for want of
looking, and an update still costs O(drones nearby).

Alarms have hysteresis: a separation alarm fires below ``separation_m`` and clears above
``separation_m·(1 + hysteresis)`` (both judged on the widened distance, a clear on the larger
widening of the pair's last two checks: each check sees one drone fresh and the other as old as
it is, and on each alone a pair heard unevenly raised and cleared an alarm every update); a
corridor alarm fires above ``corridor_m`` and clears below ``corridor_m·(1 − hysteresis)`` for
``settle`` updates in a row (GPS noise and gusts wander across the line: without it a drone
near the edge raised and cleared an alarm every few seconds, and the operator's log drowned).
Every transition is returned as an :class:`Alarm`. Keys are opaque ints (the service uses
MAVLink system ids). Not thread-safe: one lock outside.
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
#: a drone reported faster than this times the plan's speed is checked against every update
#: (the grid's search reach covers the widening of those up to it)
FAST_MARGIN = 1.25
MAX_STALE_S = 2.0  #: default cap (mission s) on the age a separation check is widened by
_NEIGHBOURS = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]


@dataclass(frozen=True, slots=True)
class Alarm:
    """A separation (``pair``) or corridor (``key``) alarm raised or cleared."""

    kind: Literal["separation", "corridor"]
    raised: bool  #: True: it fired; False: it cleared
    #: the cross-track error (corridor), or the distance checked (separation): the measured
    #: one less what the drone heard longer ago could have flown since (≥ 0)
    value_m: float
    limit_m: float
    at: float
    pair: Pair | None = None
    key: int | None = None
    #: why an alarm ended without the drone coming back (landed, lost, left its legs)
    ended: str | None = None
    measured_m: float | None = None  #: separation: the distance measured between the positions
    stale_s: float | None = None  #: separation: age of the pair's older position (mission s)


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
        time_scale: float = 1.0,
        max_stale_s: float = MAX_STALE_S,
    ):
        if not time_scale > 0.0 or not max_stale_s >= 0.0:
            raise ValueError(f"time_scale {time_scale} must be > 0, max_stale_s {max_stale_s} ≥ 0")
        self.hysteresis = hysteresis
        self.settle = settle  #: updates back inside the corridor before its alarm clears
        self.time_scale = time_scale  #: mission seconds per unit of ``now`` (wall second)
        self.max_stale_s = max_stale_s  #: the age (mission s) a check is widened by, at most
        self._watch = watch_m
        self._reset()
        self._set_plan(plan)

    def _reset(self) -> None:
        self._pos: dict[int, Vec] = {}
        self._cell_of: dict[int, tuple[int, int, int]] = {}
        self._grid: dict[tuple[int, int, int], set[int]] = {}
        self._near: dict[int, dict[int, float]] = {}
        self._pair_min: dict[Pair, float] = {}
        #: pair -> (since, worst checked, last checked, last measured, last stale_s, last
        #: widening)
        self._sep_alarms: dict[Pair, tuple[float, float, float, float, float, float]] = {}
        self._alarmed: dict[int, set[int]] = {}  #: key -> the keys it is in separation alarm with
        self._heard: dict[int, float] = {}  #: key -> the ``now`` its last position was given at
        self._vmag: dict[int, float] = {}  #: key -> |reported velocity| (0: none reported)
        self._fast: set[int] = set()  #: keys reported faster than the grid's speed
        self._latest: float | None = None  #: the latest ``now`` an update gave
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
        cfg = plan.config
        #: the plan's fastest flight (m per mission s): level at cruise speed, climbing or
        #: descending at their rates while cruising
        self.plan_speed_mps = math.hypot(
            cfg.cruise_speed_mps, max(cfg.climb_speed_mps, cfg.descent_speed_mps)
        )
        #: the grid covers the widening of drones up to this speed; faster ones: ``_fast``
        self.grid_speed_mps = FAST_MARGIN * self.plan_speed_mps
        #: search reach and grid cell: a drone further than this from a fresh position is
        #: farther than the separation even widened by the capped age at the grid's speed
        self.cell_m = max(self.reach_m, self.separation_m + self.grid_speed_mps * self.max_stale_s)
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
        cell = self.cell_m
        self._set_plan(plan)
        if self.cell_m != cell:  # other thresholds or speeds: rebuild the grid
            pos = dict(self._pos)
            self._grid.clear()
            self._cell_of.clear()
            for key, p in pos.items():
                self._place(key, p)
        self._fast = {k for k, v in self._vmag.items() if v > self.grid_speed_mps}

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
        velocity: Vec | None = None,
    ) -> list[Alarm]:
        """One position of one airborne drone (relative altitude) of ``cell`` (whose table
        its leg's seqs are in), heard at ``now`` (wall s), with the autopilot's reported
        ``velocity`` (m/s, mission time; None: not reported); returns alarm transitions."""
        p = self.projection.to_enu(lat, lon, alt)
        return self.update_enu(
            key, p, leg_from=leg_from, leg_to=leg_to, leg_rule=leg_rule, table_crc=table_crc,
            cell=cell, now=now, velocity=velocity,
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
        velocity: Vec | None = None,
    ) -> list[Alarm]:
        """:meth:`update` with the position already in the plan's ENU frame."""
        self.updates += 1
        out: list[Alarm] = []
        self._pos[key] = p
        self._place(key, p)
        self._heard[key] = now
        if self._latest is None or now > self._latest:
            self._latest = now
        v = 0.0
        if velocity is not None:
            v = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
            if not math.isfinite(v):
                v = 0.0  # no figure: the plan's speed bounds it
        self._vmag[key] = v
        if v > self.grid_speed_mps:
            self._fast.add(key)
        elif self._fast:
            self._fast.discard(key)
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
        (not "back within": it did not come back), with the figures of the pair's last check
        (checked and measured)."""
        out: list[Alarm] = []
        if self._pos.pop(key, None) is None:
            return out
        cell = self._cell_of.pop(key)
        members = self._grid[cell]
        members.discard(key)
        if not members:
            del self._grid[cell]
        for other in self._near.pop(key, {}):
            self._near[other].pop(key, None)
        for other in sorted(self._alarmed.pop(key, ())):
            self._unalarm(other, key)
            pair = _pair(key, other)
            _, _, checked, measured, stale, _ = self._sep_alarms.pop(pair)
            out.append(
                Alarm("separation", False, checked, self.separation_m, now, pair=pair,
                      ended=why, measured_m=measured, stale_s=stale)
            )  # fmt: skip
        self._heard.pop(key, None)
        self._vmag.pop(key, None)
        self._fast.discard(key)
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
        x, y, z = p
        search2, reach2 = self.cell_m**2, self.reach_m**2
        near = self._near.setdefault(key, {})
        alarmed = self._alarmed.get(key, ())
        seen: set[int] = set()
        grid, pos, heard, vmag = self._grid, self._pos, self._heard, self._vmag
        scale, cap, sep = self.time_scale, self.max_stale_s, self.separation_m
        slow = self.plan_speed_mps  # the speed bound of a drone reported slower
        for dx, dy, dz in _NEIGHBOURS:
            members = grid.get((cx + dx, cy + dy, cz + dz))
            if not members:
                continue
            for other in members:
                if other == key:
                    continue
                qx, qy, qz = pos[other]
                d2 = (x - qx) * (x - qx) + (y - qy) * (y - qy) + (z - qz) * (z - qz)
                if d2 > search2:
                    continue
                seen.add(other)
                d = math.sqrt(d2)
                stale = (now - heard[other]) * scale  # (``key``'s position is the fresh one)
                if stale > 0.0:
                    speed = vmag[other]
                    widen = (speed if speed > slow else slow) * (stale if stale < cap else cap)
                else:
                    stale = widen = 0.0
                if d2 > reach2 and d - widen >= sep and other not in near and other not in alarmed:
                    continue  # beyond the figures' reach, and clear even widened
                self._check(key, other, d, stale, widen, near, now, out)
        # beyond the search reach: drones reported faster than the grid's speed (they may
        # have flown further), and pairs in alarm (to clear them however far they parted)
        for others in (self._fast, alarmed):
            if not others:
                continue
            for other in list(others):
                if other == key or other in seen:
                    continue
                seen.add(other)
                d = math.dist(p, pos[other])
                stale, widen = self._widening(other, now)
                self._check(key, other, d, stale, widen, near, now, out)
        for other in [o for o in near if o not in seen]:  # parted beyond the search reach
            del near[other]
            self._near[other].pop(key, None)

    def _widening(self, key: int, now: float) -> tuple[float, float]:
        """How old ``key``'s position is at ``now`` (mission s), and how far it could have
        flown since (its age capped at ``max_stale_s``)."""
        stale = (now - self._heard[key]) * self.time_scale
        if stale <= 0.0:
            return 0.0, 0.0
        speed = max(self._vmag[key], self.plan_speed_mps)
        return stale, speed * min(stale, self.max_stale_s)

    def _check(
        self, key: int, other: int, d: float, stale: float, widen: float,
        near: dict[int, float], now: float, out: list[Alarm],
    ) -> None:  # fmt: skip
        """Drone ``key`` (heard at ``now``) and ``other``, ``d`` apart as measured, ``other``'s
        position ``stale`` old and ``other`` perhaps ``widen`` away from it."""
        pair = _pair(key, other)
        if d <= self.reach_m:  # the measured figures
            near[other] = d
            self._near.setdefault(other, {})[key] = d
            best = self._pair_min.get(pair)
            if best is None or d < best:
                self._pair_min[pair] = d
            if self.all_time is None or d < self.all_time[0]:
                self.all_time = (d, pair, now)
        elif other in near:
            del near[other]
            self._near[other].pop(key, None)
        if d - widen < self.separation_m or pair in self._sep_alarms:
            self._separation_alarm(pair, d, widen, stale, now, out)

    def _separation_alarm(
        self, pair: Pair, d: float, widen: float, stale: float, now: float, out: list[Alarm]
    ) -> None:
        """Raise below the separation, clear above the clear distance: on ``d`` measured less
        ``widen``; a clear also less the widening of the pair's previous check. (Each check
        sees one drone fresh and the other as old as it is: heard nearly together, then not for
        half a second, the pair is checked alternately with a 4 m and a 0.1 m widening; on
        each one alone, two drones 8 m apart raised and cleared an alarm every update.)"""
        active = self._sep_alarms.get(pair)
        sep = self.separation_m
        checked = d - widen if d > widen else 0.0
        if active is None:
            if checked < sep:
                self._sep_alarms[pair] = (now, checked, checked, d, stale, widen)
                self._alarmed.setdefault(pair[0], set()).add(pair[1])
                self._alarmed.setdefault(pair[1], set()).add(pair[0])
                out.append(
                    Alarm("separation", True, checked, sep, now, pair=pair, measured_m=d,
                          stale_s=stale)
                )  # fmt: skip
            return
        both = d - max(widen, active[5])
        if both > self.sep_clear_m:
            del self._sep_alarms[pair]
            self._unalarm(pair[0], pair[1])
            self._unalarm(pair[1], pair[0])
            out.append(
                Alarm("separation", False, both, sep, now, pair=pair, measured_m=d,
                      stale_s=stale)
            )  # fmt: skip
        else:
            worst = active[1] if active[1] < checked else checked
            self._sep_alarms[pair] = (active[0], worst, checked, d, stale, widen)

    def _unalarm(self, key: int, other: int) -> None:
        others = self._alarmed.get(key)
        if others is not None:
            others.discard(other)
            if not others:
                del self._alarmed[key]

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

    def position_ages(self) -> dict[int, float]:
        """How old each drone's position is (mission s) at the latest ``now`` an update gave."""
        latest = self._latest
        if latest is None:
            return {}
        scale = self.time_scale
        return {k: max(0.0, latest - t) * scale for k, t in self._heard.items()}

    def active_alarms(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for pair, (since, worst, checked, measured, stale, _) in sorted(self._sep_alarms.items()):
            # distance_m and measured_m: measured at the last check; checked_m and worst_m:
            # widened by what the drone heard longest ago could have flown (the alarm's own)
            out.append(
                {"kind": "separation", "pair": list(pair), "since": since,
                 "distance_m": measured, "measured_m": measured, "checked_m": checked,
                 "stale_s": stale, "worst_m": worst, "limit_m": self.separation_m}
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
        ages = self.position_ages()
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
            "position_age_s": {str(k): a for k, a in sorted(ages.items())},
            "max_position_age_s": max(ages.values()) if ages else None,
            "alarms": self.active_alarms(),
        }
