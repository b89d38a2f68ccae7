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
"""

from __future__ import annotations

import statistics
import threading
from collections import deque
from dataclasses import dataclass

from ocu.bus import PlanChanged, WaypointReached
from ocu.planning.waypoint_table import cell_tables
from ocu.service.bindings import Bindings
from ocu.service.planbook import PlanBook
from ocu.store import Database

DELAYS_KEPT = 32  #: launches whose delay the running median is taken over


@dataclass
class Pass:
    """A drone's last i^1 pass (wall clock) and its round measured between its last two."""

    at: float
    round_s: float | None = None
    index: int = 0  #: rounds since its first pass on the schedule


class Phases:
    def __init__(
        self, *, planbook: PlanBook, bindings: Bindings, db: Database, time_scale: float
    ) -> None:
        self.planbook, self.bindings, self.db, self.time_scale = planbook, bindings, db, time_scale
        self._lock = threading.Lock()
        self.passes: dict[int, Pass] = {}  #: drone -> its last i^1 pass
        #: drone -> (when, model access, whether its delay is a sample)
        self._launched: dict[int, tuple[float, float, bool]] = {}
        self._flown: set[int] = set()  #: airframes launched since this OCU started
        self._delays: deque[float] = deque(maxlen=DELAYS_KEPT)  #: wall seconds late at i^1
        self._first_delays: deque[float] = deque(maxlen=DELAYS_KEPT)  #: of first launches
        self._tables = cell_tables(planbook.mission.plan)

    def on_plan(self, event: PlanChanged) -> None:
        self._tables = cell_tables(event.mission.plan)
        if event.cause == "new":
            with self._lock:
                self.passes.clear()
                self._launched.clear()

    def round_wall(self, drone: int) -> float:
        """The drone's round (wall seconds): measured, else the model's."""
        with self._lock:
            seen = self.passes.get(drone)
        if seen is not None and seen.round_s is not None:
            return seen.round_s
        return float(self.planbook.mission.schedule.round_s[drone]) / self.time_scale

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
        nominal = float(self.planbook.mission.schedule.round_s[drone]) / self.time_scale
        with self._lock:
            launched = self._launched.pop(drone, None)
            if launched is not None:  # its first pass after a launch: how late the model was
                late = event.at - launched[0] - launched[1]
                (self._delays if launched[2] else self._first_delays).append(late)
            seen = self.passes.get(drone)
            measured = None if seen is None else seen.round_s
            flown = launched is None  # (a round, not a launch's arrival)
            if flown and seen is not None and 0.5 * nominal < event.at - seen.at < 1.5 * nominal:
                measured = event.at - seen.at
            if seen is None:  # its first: counted from the schedule's epoch
                slot = next(s for s in self.planbook.mission.schedule.slots if s.drone == drone)
                epoch = float(self.db.get_meta("epoch") or event.at)
                origin = epoch + slot.cycle_start_s / self.time_scale
                index = max(0, round((event.at - origin) / nominal))
            else:
                index = seen.index + max(1, round((event.at - seen.at) / (measured or nominal)))
            self.passes[drone] = Pass(event.at, measured, index)

    def arriving(self, drone: int) -> bool:
        """Launched, and not yet at i^1: not on its cycle."""
        with self._lock:
            return drone in self._launched

    def index_at(self, drone: int, at: float) -> int:
        """The index of the drone's pass at ``at`` (wall), counted on from its last."""
        seen = self.last(drone)
        if seen is None:
            return 0
        return seen.index + round((at - seen.at) / self.round_wall(drone))

    def launched(self, drone: int, sysid: int, at: float, access_s: float) -> None:
        """A launch of ``drone`` (airframe ``sysid``) left at ``at`` (wall) on a flight of
        ``access_s`` mission seconds to i^1 by the model. An airframe's first launch waits for
        its autopilot to start up (the EKF, its GPS): not a sample of a launch's delay."""
        with self._lock:
            sample = sysid in self._flown
            self._flown.add(sysid)
            self._launched[drone] = (at, access_s / self.time_scale, sample)

    def delay(self) -> float:
        """How much later than the model a launch reaches i^1 (wall seconds): the median of
        launches of airframes flown before; until there are any, the least late first launch
        (the others waited on their autopilots starting up)."""
        with self._lock:
            if self._delays:
                return statistics.median(self._delays)
            return min(self._first_delays, default=0.0)

    def next_launch(self, drone: int, now: float, *, access_s: float | None = None) -> float:
        """The next launch instant (wall) that brings the drone to i^1 at its phase, for a
        flight whose model time to i^1 is ``access_s`` mission seconds (default: from its
        pad, as the schedule has it)."""
        mission = self.planbook.mission
        slot = next(s for s in mission.schedule.slots if s.drone == drone)
        access = slot.access_s if access_s is None else access_s
        fly = access / self.time_scale + self.delay()
        seen = self.last(drone)
        if seen is not None:  # its own phase, as flown
            period = self.round_wall(drone)
            k = max(0.0, (now + fly - seen.at) // period) + 1.0
            return seen.at + k * period - fly
        period = float(mission.schedule.round_s[drone]) / self.time_scale
        epoch = float(self.db.get_meta("epoch") or now)
        first = epoch + slot.cycle_start_s / self.time_scale - fly  # its first cycle start
        k = max(0.0, (now - first) // period) + 1.0
        return first + k * period
