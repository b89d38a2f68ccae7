"""Phases: when each swarm ID really passes its first waypoint i^1, and when to launch an
airframe so that it passes there at that phase (every relaunch, swap and replacement keeps the
stagger of the launch schedule).

The schedule's times come from the timing model (:mod:`ocu.planning.timing`: straight legs at
the plan's speeds). Real drones brake to rest at every vertex, and a launch waits for its
preparation, arming and the EKF, so rounds and launches take longer than the model says —
by the same amount for every drone of a cell, so the stagger holds, but a relaunch timed on the
model would come back off its phase by more every round. So a drone's phase is taken from its
own passes as its agent reports them (``MISSION_ITEM_REACHED`` of i^1): its last pass and its
measured round; and a launch's flight to i^1 is the model's plus the delay measured on the
launches flown so far (a running median). Before a drone has passed i^1, the schedule's epoch
and the model are all there is.

Every figure is kept in **mission seconds** (:class:`ocu.fleet.clock.MissionClock`: the rate
the vehicles' own clocks run at, from their telemetry) and turned into a wall instant only when
a launch is timed. On wall seconds, a stand-in slowed unevenly by a busy machine (x20 falling to
x14) made a measured round stale within the round, a round slower than 1.5x the model's was not
taken at all, and a swap spare reached i^1 half a round after the ID had last passed there.
"""

from __future__ import annotations

import json
import math
import statistics
import threading
from collections import deque
from dataclasses import dataclass
from itertools import pairwise

from ocu.bus import PlanChanged, WaypointReached
from ocu.fleet.clock import MissionClock
from ocu.planning.rotation import LATE_SHARE
from ocu.planning.schedule import cycle_times
from ocu.planning.waypoint_table import cell_tables
from ocu.service.bindings import Bindings
from ocu.service.planbook import PlanBook
from ocu.store import Database

DELAYS_KEPT = 32  #: launches whose delay the running median is taken over
PASSES_META = "phases"  #: database meta key of each drone's last pass (kept across a restart)
CLOCK_META = "mission_clock"  #: ... and of the mission clock's state (its vehicles' offsets)
EPOCH_META = "epoch_mission"  #: ... of the schedule's epoch in mission time (wall, mission)
DELAYS_META = "launch_delays"  #: ... of the launches' delays (mission seconds)
LAGS_META = "phase_lags"  #: ... and of the IDs behind their phases, and the launches' aims
SAVE_EVERY_S = 5.0  #: the last passes are saved at most this often (wall seconds)


@dataclass
class Pass:
    """A drone's last i^1 pass and its round measured between its last two."""

    at: float  #: wall clock
    round_m: float | None = None  #: mission seconds
    index: int = 0  #: rounds since its first pass on the schedule
    m: float | None = None  #: mission time of the pass (None: the clock's at ``at``)


class Phases:
    def __init__(
        self, *, planbook: PlanBook, bindings: Bindings, db: Database, time_scale: float,
        clock: MissionClock | None = None,
    ) -> None:  # fmt: skip
        self.planbook, self.bindings, self.db = planbook, bindings, db
        self.clock = clock if clock is not None else MissionClock(time_scale)
        self.clock.scale = time_scale
        self._lock = threading.Lock()
        self.passes: dict[int, Pass] = {}  #: drone -> its last i^1 pass
        #: drone -> (when, in mission time; model access, mission s; whether a delay sample)
        self._launched: dict[int, tuple[float, float, bool]] = {}
        self._flown: set[int] = set()  #: airframes launched since this OCU started
        self._delays: deque[float] = deque(maxlen=DELAYS_KEPT)  #: mission seconds late at i^1
        self._first_delays: deque[float] = deque(maxlen=DELAYS_KEPT)  #: of first launches
        self._tables = cell_tables(planbook.mission.plan)
        #: drone -> (vertex, level) of each waypoint of its cycle -> (model mission seconds
        #: from there on to i^1, of the leg that ends there): see :meth:`next_pass`
        self._to_home: dict[int, dict[tuple[int, int], tuple[float, float]]] = {}
        #: (the schedule, each drone's first pass on it): see :meth:`_first_index`
        self._starts: tuple[object, dict[int, float]] = (None, {})
        #: drone -> its last pass before this OCU started (wall, index, round in mission s,
        #: mission time): a restarted OCU counts its passes on from there, not from the
        #: schedule's epoch
        self._before: dict[int, tuple[float, int, float | None, float | None]] = {
            int(d): (
                float(v[0]), int(v[1]), None if v[2] is None else float(v[2]),
                None if len(v) < 4 or v[3] is None else float(v[3]),
            )
            for d, v in json.loads(db.get_meta(PASSES_META) or "{}").items()
        }  # fmt: skip
        self.clock.restore(json.loads(db.get_meta(CLOCK_META) or "{}"))
        #: the epoch's mission time, read on the clock that saw it (see :meth:`_epoch_m`)
        self._epoch: tuple[float, float] | None = None
        kept = json.loads(db.get_meta(EPOCH_META) or "null")
        if isinstance(kept, list) and len(kept) == 2:
            self._epoch = (float(kept[0]), float(kept[1]))
        delays = json.loads(db.get_meta(DELAYS_META) or "{}")
        self._delays.extend(float(x) for x in delays.get("flown", []))
        self._first_delays.extend(float(x) for x in delays.get("first", []))
        kept_lags = json.loads(db.get_meta(LAGS_META) or "{}")
        #: drone -> the mission time of the i^1 pass its launch was timed for (its phase);
        #: the launch's first pass there says how far off its phase the ID flies since
        self._aims = {int(d): float(x) for d, x in kept_lags.get("aims", {}).items()}
        #: drone -> mission seconds its ID passes i^1 behind its phase (a launch that left
        #: late, or arrived late): its next launch is timed on its phase, not on the late
        #: passes, so the lags of one ID's launches do not add up
        self._lags = {int(d): float(x) for d, x in kept_lags.get("lags", {}).items()}
        self._aims_kept = set(self._aims)  #: aims from before a restart (mission time)
        self._behind: dict[int, float] = {}  #: drone -> how late its timed launch leaves
        self._saved_at = -math.inf

    def on_plan(self, event: PlanChanged) -> None:
        self._tables = cell_tables(event.mission.plan)
        self._to_home = {}
        if event.cause == "new":
            with self._lock:
                self.passes.clear()
                self._launched.clear()
                self._before.clear()
                self._epoch = None
                self._aims.clear()
                self._lags.clear()
                self._behind.clear()
            self.db.set_meta(PASSES_META, "{}")
            self._save_lags()
            self.db.set_meta(EPOCH_META, "null")

    def _save(self, now: float) -> None:
        """Each drone's last pass, for a restarted OCU (at most every SAVE_EVERY_S)."""
        if now - self._saved_at < SAVE_EVERY_S:
            return
        self._saved_at = now
        with self._lock:
            rows = {str(d): [p.at, p.index, p.round_m, p.m] for d, p in self.passes.items()}
            # (a pass from before a restart whose mission time is not this clock's: its
            # mission time is dropped, so a later restart counts it on the wall clock)
            same = self.clock.continuous
            rows = {
                str(d): [a, i, r, m if same else None] for d, (a, i, r, m) in self._before.items()
            } | rows
            # (a relaunch is timed on them: with none kept, a swap due after a restart left
            # the median delay later than its phase, 60 s in the soak)
            delays = {"flown": list(self._delays), "first": list(self._first_delays)}
        self.db.set_meta(PASSES_META, json.dumps(rows))
        self.db.set_meta(CLOCK_META, json.dumps(self.clock.state()))
        self.db.set_meta(DELAYS_META, json.dumps(delays))

    def _save_lags(self) -> None:
        """The lags and aims, for a restarted OCU (they change once or twice a launch)."""
        with self._lock:
            kept = {"lags": dict(self._lags), "aims": dict(self._aims)}
        self.db.set_meta(LAGS_META, json.dumps(kept))

    def lag(self, drone: int) -> float:
        """Mission seconds the drone's ID passes i^1 behind its phase (negative: ahead)."""
        with self._lock:
            return self._lags.get(drone, 0.0)

    @property
    def time_scale(self) -> float:
        """The configured speedup: the mission clock's rate until it is measured."""
        return self.clock.scale

    @time_scale.setter
    def time_scale(self, scale: float) -> None:
        self.clock.scale = scale

    def _nominal(self, drone: int) -> float:
        return float(self.planbook.mission.schedule.round_s[drone])

    def round_m(self, drone: int) -> float:
        """The drone's round (mission seconds): measured (in this OCU, else before its
        restart), else the model's."""
        with self._lock:
            seen = self.passes.get(drone)
            before = self._before.get(drone) if seen is None else None
        if seen is not None and seen.round_m is not None:
            return seen.round_m
        if before is not None and before[2] is not None:
            return before[2]
        return self._nominal(drone)

    def round_wall(self, drone: int) -> float:
        """The drone's round in wall seconds, at the mission clock's rate now."""
        return self.clock.wall_s(self.round_m(drone))

    def _m(self, seen: Pass) -> float:
        return self.clock.at(seen.at) if seen.m is None else seen.m

    def next_pass(self, drone: int, now: float, *, heading_to: int | None = None) -> float | None:
        """The wall instant of the drone's next i^1 pass after ``now`` on its phase (passes
        not reported, a link down, keep it); None before its first.

        ``heading_to``, the table seq of the leg the drone flies now (its agent's fresh
        report), says which pass is next when the clock alone cannot: a round flown slower
        than the one the phase counts (wind, a first round timed on the model) has passed the
        counted instant before its drone has reached i^1. Counted on the clock alone, that
        pass was taken as flown and the next one a round later: the soak's drone 14 was told
        to land "in 608 s", and landed at the pass 10 s away, while its neighbour was away."""
        seen = self.last(drone)
        if seen is None:
            return None
        t, m0, here = self.round_m(drone), self._m(seen), self.clock.at(now)
        m = m0 + max(1.0, (here - m0) // t + 1.0) * t
        ahead = None if heading_to is None else self._ahead(drone, heading_to)
        if ahead is not None:
            # it reaches i^1 between once it ends this leg and once it has flown all of it;
            # the pass of its phase nearest that, held inside it. A leg report that
            # disagrees by more than a quarter round (the leg to i^1 still reported just
            # after the pass) is not taken: the clock's count stands
            scale = t / self._nominal(drone)
            soonest = here + scale * ahead[0]
            latest = soonest + scale * ahead[1]
            on_phase = m0 + max(1.0, float(round((0.5 * (soonest + latest) - m0) / t))) * t
            held = min(max(on_phase, soonest), latest)
            if abs(held - on_phase) <= 0.25 * t:
                m = held
        return self.clock.wall_of(m, now)

    def _ahead(self, drone: int, seq: int) -> tuple[float, float] | None:
        """Model mission seconds from the end of the leg to ``seq`` on to the drone's next
        i^1, and of that leg; None when ``seq`` is no waypoint of its cycle (a pad)."""
        plan = self.planbook.mission.plan
        if not 0 <= drone < plan.drones:
            return None
        cell, i = plan.cell_of(drone)
        place = self._tables[cell.index].where(seq)
        if place is None or place.vertex is None or place.level is None:
            return None
        table = self._to_home.get(drone)
        if table is None:
            route, arrive, round_s, _ = cycle_times(cell, i, plan)
            legs = [round_s - float(arrive[-1])] + [float(b - a) for a, b in pairwise(arrive)]
            table = {
                w: ((round_s - float(at)) % round_s, leg)
                for w, at, leg in zip(route, arrive, legs, strict=True)
            }
            self._to_home[drone] = table
        return table.get((place.vertex, place.level))

    def last(self, drone: int) -> Pass | None:
        with self._lock:
            return self.passes.get(drone)

    def has_phase(self, drone: int) -> bool:
        """Has the drone flown a pass (in this OCU, or kept from before its restart)?"""
        with self._lock:
            return drone in self.passes or drone in self._before

    def kept(self, drone: int) -> Pass | None:
        """The drone's last pass before this OCU started, while the mission clock carries
        its mission time on (None otherwise, or once it has passed again)."""
        with self._lock:
            got = self._before.get(drone)
        if got is None or got[3] is None or not self.clock.continuous:
            return None
        return Pass(got[0], got[2], got[1], got[3])

    def _aim(self, drone: int, m: float, behind: float) -> None:
        """The drone's next launch is timed for its i^1 pass at mission time ``m``, leaving
        ``behind`` mission seconds late for it."""
        with self._lock:
            self._aims[drone] = m
            self._behind[drone] = behind
            self._aims_kept.discard(drone)
        self._save_lags()

    def behind_s(self, drone: int) -> float:
        """How late (mission seconds) the drone's last launch timed by :meth:`next_launch`
        leaves for the pass it is timed for: 0 when on time."""
        with self._lock:
            return self._behind.get(drone, 0.0)

    def on_reached(self, event: WaypointReached) -> None:
        drone = self.bindings.drone_of(event.airframe.sysid)
        plan = self.planbook.mission.plan
        if drone is None or not 0 <= drone < plan.drones:
            return
        cell, i = plan.cell_of(drone)
        place = self._tables[cell.index].where(event.seq)
        if place is None or place.vertex != i or place.level != 1:
            return
        nominal = self._nominal(drone)
        m = self.clock.at(event.at)
        with self._lock:
            launched = self._launched.pop(drone, None)
            if launched is not None:  # its first pass after a launch: how late the model was
                late = m - launched[0] - launched[1]
                (self._delays if launched[2] else self._first_delays).append(late)
            seen = self.passes.get(drone)
            measured = None if seen is None else seen.round_m
            flown = launched is None  # (a round, not a launch's arrival)
            last = None if seen is None else self._m(seen)
            if flown and last is not None and 0.5 * nominal < m - last < 1.5 * nominal:
                measured = m - last
            before = self._before.pop(drone, None)
            aim = self._aims.pop(drone, None) if launched is not None or seen is None else None
            if aim is not None and drone in self._aims_kept and not self.clock.continuous:
                aim = None  # (another clock's mission time)
            self._aims_kept.discard(drone)
            if launched is not None or aim is not None:  # a launch's first pass: its lag
                period = measured or nominal
                off = 0.0 if aim is None else m - aim
                self._lags[drone] = off - period * round(off / period)
        if launched is not None or aim is not None:
            self._save_lags()
        if seen is None and before is not None:
            # its first since this OCU started: counted on from its last pass before
            measured = before[2]
            index = self._from_kept(drone, before, m, event.at, least=1)
        elif seen is None or last is None:  # its first: counted from the schedule's epoch
            index = self._first_index(drone, m)
        else:
            index = seen.index + max(1, round((m - last) / (measured or nominal)))
        with self._lock:
            self.passes[drone] = Pass(event.at, measured, index, m)
        self._save(event.at)

    def _from_kept(
        self, drone: int, before: tuple[float, int, float | None, float | None], m: float,
        wall: float, *, least: int = 0,
    ) -> int:  # fmt: skip
        """The index of a pass at mission time ``m`` (wall ``wall``) counted on from a drone's
        last pass before this OCU started: by the mission time since, as the vehicles' clocks
        carried on; with none kept, by the wall time since at the vehicles' rate now. (From
        the epoch, hours back, a rate off by a third put every index of a restarted OCU's
        patterns astray.)"""
        period = before[2] or self._nominal(drone)
        since = (wall - before[0]) * self.clock.rate
        if self.clock.continuous and before[3] is not None and m >= before[3]:
            since = m - before[3]
        return before[1] + max(least, round(since / period))

    def _epoch_m(self) -> float | None:
        """The schedule's epoch (a wall instant: the launch-all's) in mission time; None
        before there is one. Read on the clock that saw it and kept: a restarted clock maps
        only its own span, and the epoch read back from it, an hour earlier, on its first
        half-second's slope, was up to half a round off, so IDs away across the soak's
        restart were counted at a pass off their own, and their swaps told home as they
        arrived."""
        epoch = self.db.get_meta("epoch")
        if not epoch:
            return None
        wall = float(epoch)
        kept = self._epoch
        if kept is not None and kept[0] == wall and self.clock.continuous:
            return kept[1]
        m = self.clock.at(wall)
        if kept != (wall, m) and self.clock.spans(wall):
            self._epoch = (wall, m)
            self.db.set_meta(EPOCH_META, json.dumps([wall, m]))
        return m

    def _first_index(self, drone: int, m: float) -> int:
        """The index of a drone's first pass at mission time ``m``: from the schedule's epoch."""
        schedule = self.planbook.mission.schedule
        if self._starts[0] is not schedule:  # (asked per candidate pass by the stagger)
            self._starts = (schedule, {x.drone: x.cycle_start_s for x in schedule.slots})
        epoch = self._epoch_m()
        origin = (m if epoch is None else epoch) + self._starts[1][drone]
        return max(0, round((m - origin) / self._nominal(drone)))

    def arriving(self, drone: int) -> bool:
        """Launched, and not yet at i^1: not on its cycle."""
        with self._lock:
            return drone in self._launched

    def arrival(self, drone: int, now: float) -> float | None:
        """The wall instant a drone on its way out (launched, not yet at i^1: a first launch,
        a relaunch, a swap or a replacement) reaches i^1, by its launch's model flight and the
        delay launches have shown; None for a drone not on its way out."""
        with self._lock:
            launched = self._launched.get(drone)
            if launched is None:
                return None
        return self.clock.wall_of(launched[0] + launched[1] + self.delay_m(), now)

    def index_at(self, drone: int, at: float) -> int:
        """The index of the drone's pass at ``at`` (wall), counted on from its last — in this
        OCU, else from before its restart, as its next pass will be counted — or, before its
        first, from the schedule's epoch. (An ID away across a restart was counted from the
        epoch: the soak's swap for drone 13 was told home as it arrived, its slot's pass by
        that count, and its vertices waited 1.58 rounds.)"""
        seen = self.last(drone)
        m = self.clock.at(at)
        if seen is None:
            with self._lock:
                before = self._before.get(drone)
            if before is not None:
                return self._from_kept(drone, before, m, at)
            return self._first_index(drone, m)
        return seen.index + round((m - self._m(seen)) / self.round_m(drone))

    def launched(self, drone: int, sysid: int, at: float, access_s: float) -> None:
        """A launch of ``drone`` (airframe ``sysid``) left at ``at`` (wall) on a flight of
        ``access_s`` mission seconds to i^1 by the model. An airframe's first launch waits for
        its autopilot to start up (the EKF, its GPS): not a sample of a launch's delay."""
        m = self.clock.at(at)
        with self._lock:
            sample = sysid in self._flown
            self._flown.add(sysid)
            self._launched[drone] = (m, access_s, sample)

    def delay_m(self) -> float:
        """How much later than the model a launch reaches i^1 (mission seconds): the median
        of launches of airframes flown before; until there are any, the least late first
        launch (the others waited on their autopilots starting up)."""
        with self._lock:
            if self._delays:
                return statistics.median(self._delays)
            return min(self._first_delays, default=0.0)

    def fly_wall(self, access_s: float) -> float:
        """A launch's flight to i^1 (wall seconds, at the rate now) for a model flight of
        ``access_s`` mission seconds, as launches have flown it."""
        return self.clock.wall_s(access_s + self.delay_m())

    def next_launch(self, drone: int, now: float, *, access_s: float | None = None) -> float:
        """The next launch instant (wall) that brings the drone to i^1 at its phase, for a
        flight whose model time to i^1 is ``access_s`` mission seconds (default: from its
        pad, as the schedule has it)."""
        mission = self.planbook.mission
        slot = next(s for s in mission.schedule.slots if s.drone == drone)
        access = slot.access_s if access_s is None else access_s
        fly = access + self.delay_m()  # mission seconds from here on
        here = self.clock.at(now)
        # its own phase, as flown (from before a restart too: from the schedule's epoch, hours
        # back at the plan's round, a swap bound after a restart was off its phase)
        seen = self.last(drone) or self.kept(drone)
        if seen is not None:
            period = seen.round_m or self._nominal(drone)
            last = self._m(seen) - self.lag(drone)  # its phase: a late launch's lag taken back
            k = max(0.0, (here + fly - last) // period) + 1.0
            # found a little past its phase's launch instant (its airframe charged seconds
            # too late): it leaves now, that much behind, rather than a round later
            behind = here + fly - (last + (k - 1.0) * period)
            if k >= 2.0 and behind <= LATE_SHARE * period:
                self._aim(drone, last + (k - 1.0) * period, behind)
                return now
            self._aim(drone, last + k * period, 0.0)
            return self.clock.wall_of(last + k * period - fly, now)
        with self._lock:
            self._behind.pop(drone, None)  # (timed on the schedule: on time)
        period = self._nominal(drone)
        epoch = self._epoch_m()
        origin = here if epoch is None else epoch
        first = origin + slot.cycle_start_s - fly  # its first cycle start
        k = max(0.0, (here - first) // period) + 1.0
        return self.clock.wall_of(first + k * period, now)
