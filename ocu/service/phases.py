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

from ocu.bus import PlanChanged, WaypointReached
from ocu.fleet.clock import MissionClock
from ocu.planning.waypoint_table import cell_tables
from ocu.service.bindings import Bindings
from ocu.service.planbook import PlanBook
from ocu.store import Database

DELAYS_KEPT = 32  #: launches whose delay the running median is taken over
PASSES_META = "phases"  #: database meta key of each drone's last pass (kept across a restart)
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
        #: drone -> its last pass before this OCU started (wall, index, round in mission s):
        #: a restarted OCU counts its passes on from there, not from the schedule's epoch
        self._before: dict[int, tuple[float, int, float | None]] = {
            int(d): (float(v[0]), int(v[1]), None if v[2] is None else float(v[2]))
            for d, v in json.loads(db.get_meta(PASSES_META) or "{}").items()
        }
        self._saved_at = -math.inf

    def on_plan(self, event: PlanChanged) -> None:
        self._tables = cell_tables(event.mission.plan)
        if event.cause == "new":
            with self._lock:
                self.passes.clear()
                self._launched.clear()
                self._before.clear()
            self.db.set_meta(PASSES_META, "{}")

    def _save(self, now: float) -> None:
        """Each drone's last pass, for a restarted OCU (at most every SAVE_EVERY_S)."""
        if now - self._saved_at < SAVE_EVERY_S:
            return
        self._saved_at = now
        with self._lock:
            rows = {str(d): [p.at, p.index, p.round_m] for d, p in self.passes.items()}
            rows = {str(d): [a, i, r] for d, (a, i, r) in self._before.items()} | rows
        self.db.set_meta(PASSES_META, json.dumps(rows))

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
        """The drone's round (mission seconds): measured, else the model's."""
        with self._lock:
            seen = self.passes.get(drone)
        if seen is not None and seen.round_m is not None:
            return seen.round_m
        return self._nominal(drone)

    def round_wall(self, drone: int) -> float:
        """The drone's round in wall seconds, at the mission clock's rate now."""
        return self.clock.wall_s(self.round_m(drone))

    def _m(self, seen: Pass) -> float:
        return self.clock.at(seen.at) if seen.m is None else seen.m

    def next_pass(self, drone: int, now: float) -> float | None:
        """The wall instant of the drone's next i^1 pass after ``now`` on its phase (passes
        not reported, a link down, keep it); None before its first."""
        seen = self.last(drone)
        if seen is None:
            return None
        t, m0, here = self.round_m(drone), self._m(seen), self.clock.at(now)
        k = max(1.0, (here - m0) // t + 1.0)
        return self.clock.wall_of(m0 + k * t, now)

    def last(self, drone: int) -> Pass | None:
        with self._lock:
            return self.passes.get(drone)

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
        epoch = self.db.get_meta("epoch")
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
            if (last is None or seen is None) and before is not None:
                # its first since this OCU started: counted on from its last pass before (the
                # wall time since, at the vehicles' rate now); from the epoch, hours back, a
                # rate off by a third put every index of a restarted OCU's patterns astray
                measured = before[2]
                since = (event.at - before[0]) * self.clock.rate
                index = before[1] + max(1, round(since / (measured or nominal)))
            elif last is None or seen is None:  # its first: counted from the schedule's epoch
                slot = next(s for s in self.planbook.mission.schedule.slots if s.drone == drone)
                origin = (m if epoch is None else self.clock.at(float(epoch))) + slot.cycle_start_s
                index = max(0, round((m - origin) / nominal))
            else:
                index = seen.index + max(1, round((m - last) / (measured or nominal)))
            self.passes[drone] = Pass(event.at, measured, index, m)
        self._save(event.at)

    def arriving(self, drone: int) -> bool:
        """Launched, and not yet at i^1: not on its cycle."""
        with self._lock:
            return drone in self._launched

    def index_at(self, drone: int, at: float) -> int:
        """The index of the drone's pass at ``at`` (wall), counted on from its last."""
        seen = self.last(drone)
        if seen is None:
            return 0
        return seen.index + round((self.clock.at(at) - self._m(seen)) / self.round_m(drone))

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
        seen = self.last(drone)
        if seen is not None:  # its own phase, as flown
            period, last = self.round_m(drone), self._m(seen)
            k = max(0.0, (here + fly - last) // period) + 1.0
            return self.clock.wall_of(last + k * period - fly, now)
        period = self._nominal(drone)
        epoch = self.db.get_meta("epoch")
        origin = here if epoch is None else self.clock.at(float(epoch))
        first = origin + slot.cycle_start_s - fly  # its first cycle start
        k = max(0.0, (here - first) // period) + 1.0
        return self.clock.wall_of(first + k * period, now)
