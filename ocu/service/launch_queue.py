"""The launch queue (Algorithm 1, step 5): scheduled launches, run when due, one at a time
where launch/landing legs conflict (time division at the maintenance site).

Scheduled launches are persisted with their due time, so a restarted OCU finishes a schedule
(shifted by its downtime, keeping the spacing) without launching anything twice; STOP cancels
them for good. A drone the operator stopped or recalled is *held*: nothing relaunches it until
the operator launches it again. A due launch first waits, said once per cause, for its agent
to be heard, its airframe's preflight verdict (:mod:`ocu.preflight`) and its 3-D GPS fix; a
refused preflight fails the launch with the differences; its launch path is checked from
where it stands; then its airframe gets the drone's fence (:mod:`ocu.preflight.fence`, holding
where it stands when that is off the pad), then its table.

Time comes from the injected ``clock`` (wall seconds), so the queue runs on simulated time in
tests; the work of a launch (preparation, MISSION_START) runs on the given pool.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, replace

import numpy as np

from firmware_rules import LAUNCH, AgentState
from ocu.bus import Bus, LaunchFrom, PlanChanged
from ocu.errors import AgentSilent, OcuError
from ocu.planning.rotation import LATE_SHARE
from ocu.preflight.check import Preflight
from ocu.preflight.fence import Fences
from ocu.safety.launch_path import launch_path
from ocu.service.access import AccessLegs
from ocu.service.agents import AgentLink
from ocu.service.bindings import Bindings
from ocu.service.drones import Drones
from ocu.service.events import EventLog
from ocu.service.launch_site import LaunchSite
from ocu.service.phases import Phases
from ocu.service.planbook import PlanBook
from ocu.store import Database

log = logging.getLogger("ocu.launch")

AGENT_WAIT_S = 30.0  #: wall seconds a due launch waits for a drone's agent to be heard
FIX_WAIT_S = 120.0  #: wall seconds a due launch waits for its airframe's 3-D GPS fix
PREFLIGHT_WAIT_S = 60.0  #: ... for its airframe's preflight verdict (ocu.preflight)
TAKEN_S = 30.0  #: wall seconds after its launch was accepted, an ENDED state ends it
ENDED = frozenset({AgentState.ABORTED, AgentState.OVERRIDE})  #: a launch that did not take


@dataclass(frozen=True, slots=True)
class Scheduled:
    drone: int
    due: float  #: wall-clock time of the launch
    row: int  #: its command row in the database
    #: its mission time (the mission clock's): the wall time follows the vehicles' rate
    mission: float | None = None


def _due(detail: str) -> tuple[float, float | None]:
    """A scheduled launch's due as kept in its command row: wall, and mission time (None in
    rows from before it was kept)."""
    words = detail.split()
    return float(words[0]), float(words[-1]) if len(words) > 1 else None


class LaunchQueue:
    def __init__(
        self, *, db: Database, events: EventLog, planbook: PlanBook, bindings: Bindings,
        drones: Drones, agents: AgentLink, site: LaunchSite, pool: Executor,
        time_scale: float = 1.0, clock: Callable[[], float] = time.time,
        launch_hold: Callable[[], str | None] = lambda: None,
        preflight: Preflight | None = None, fences: Fences | None = None, bus: Bus | None = None,
    ) -> None:  # fmt: skip
        self.db, self.events, self.planbook, self.bindings = db, events, planbook, bindings
        self.drones, self.agents, self.site, self._pool = drones, agents, site, pool
        self._time_scale = time_scale
        self.clock = clock
        self.launch_hold = launch_hold  #: why launches are held now (None: they are not)
        #: every launch needs its airframe's preflight verdict (None only in the schedule's
        #: own unit tests, which launch nothing; the service always gives one)
        self.preflight = preflight
        self.fences = fences  #: each launch first gives the airframe its drone's fence
        self.bus = bus  #: hears where each launch takes off from (LaunchFrom)
        self.lock = threading.RLock()
        self.pending: dict[int, Scheduled] = {}
        self.launching: set[int] = set()  #: sent to the pool, not yet off the ground
        self._sent: dict[int, float] = {}  #: drone -> when its launch command was accepted
        #: the time division
        self.access = AccessLegs(planbook, drones, time_scale, drones.fleet.mission_clock)
        self._waits: dict[int, tuple[float, str]] = {}  #: drone -> (since, for what) it waits
        self._crossing_said: dict[int, str] = {}  #: drone -> the crossing it was told it waits for
        self._generation: dict[int, int] = {}  #: bumped by a cancel: ends launches in flight
        #: drone -> its due kept across a restart (wall, mission): timed again on its phase
        self._rephase: dict[int, tuple[float, float | None]] = {}
        self.closed = False
        #: each drone's phase as flown (relaunches keep it); told of every launch
        self.phases = Phases(
            planbook=planbook, bindings=bindings, db=db, time_scale=time_scale,
            clock=drones.fleet.mission_clock,
        )  # fmt: skip
        #: told of every failed launch (drone, reason): the recharge rotation hears refusals
        self.on_failed: Callable[[int, str], None] | None = None
        self.stopping = db.get_meta("stopping") == "1"  #: STOP-all in force
        self.held: set[int] = set(json.loads(db.get_meta("hold") or "[]"))
        #: airframe -> (drone, x, y): its last launch left from there, not from its pad
        self._origins: dict[int, tuple[int, float, float]] = {
            int(k): (int(v[0]), float(v[1]), float(v[2]))
            for k, v in json.loads(db.get_meta("launch_origins") or "{}").items()
        }
        self._resume()
        self._restore_paths()

    @property
    def time_scale(self) -> float:
        """Mission seconds per wall second (the phases and the time division keep the same)."""
        return self._time_scale

    @time_scale.setter
    def time_scale(self, scale: float) -> None:
        self._time_scale = scale
        self.phases.time_scale = scale  # (the time division shares the phases' clock)

    # -- state -------------------------------------------------------------------------------
    def queued(self, drone: int) -> bool:
        """Scheduled or being launched right now."""
        with self.lock:
            return drone in self.pending or drone in self.launching

    def mission_s(self, wall_s: float) -> float:
        """A span of wall seconds in mission seconds, at the vehicles' rate now (what the
        operator is told: a stand-in slowed down flies fewer mission seconds a wall second)."""
        return wall_s * self.phases.clock.rate

    def next_phase(self, drone: int, now: float, *, access_s: float | None = None) -> float:
        """The next launch instant that puts the drone on its cycle at its phase
        (:meth:`ocu.service.phases.Phases.next_launch`): every relaunch, swap and replacement
        keeps the stagger."""
        return self.phases.next_launch(drone, now, access_s=access_s)

    def due(self, drone: int) -> float | None:
        """When the drone's scheduled launch is due (None: none is scheduled)."""
        with self.lock:
            s = self.pending.get(drone)
            return None if s is None else s.due

    def prepare_ahead(self, drone: int) -> None:
        """A launch due later (launch-all, a swap) is prepared now, on the pool: its airframe's
        preflight verdict, then its table. Problems show early and the launch leaves on time;
        what fails here is tried, and said, at the launch itself."""
        self._pool.submit(self._prepare_ahead, drone, self._generation.get(drone, 0))

    def _prepare_ahead(self, drone: int, generation: int) -> None:
        try:
            sysid = self.bindings.sysid_of(drone)
            if self.preflight is not None:
                self.preflight.require(sysid)
            if self._generation.get(drone, 0) == generation:  # not cancelled meanwhile
                self.agents.prepare(drone, quiet=True)
        except OcuError as exc:
            log.info("early preparation of drone %d failed (%s); retried at launch", drone, exc)
        except Exception:
            if not self.closed:
                log.exception("early preparation of drone %d; retried at launch", drone)

    def hold(self, drones: list[int] | None) -> None:
        with self.lock:
            self.held.update(self.bindings.drones() if drones is None else drones)
            self._save_hold()

    def release(self, drones: list[int] | None) -> None:
        with self.lock:
            if drones is None:
                self.held.clear()
            else:
                self.held.difference_update(drones)
            self._save_hold()

    def set_stopping(self, stopping: bool) -> None:
        with self.lock:
            self.stopping = stopping
            self.db.set_meta("stopping", "1" if stopping else "0")

    def _save_hold(self) -> None:
        self.db.set_meta("hold", json.dumps(sorted(self.held)))

    def on_plan(self, event: PlanChanged) -> None:
        """A new plan: every scheduled launch, launch under way, hold, STOP and the schedule's
        epoch are forgotten (the bindings have been reset before: see ``OcuService._wire``)."""
        if event.cause != "new":
            return
        with self.lock:
            self.cancel("a new plan was made")
            self.launching.clear()
            self._sent.clear()
            self._waits.clear()
            self.release(None)
            self.set_stopping(False)
            self.db.set_meta("epoch", "")
            self._origins.clear()
            self.db.set_meta("launch_origins", "{}")

    # -- scheduling --------------------------------------------------------------------------
    def schedule(self, drone: int, due: float, why: str) -> Scheduled | None:
        """Queue a launch (persisted); never twice for one drone, nor for one in flight."""
        with self.lock:
            if self.queued(drone) or self.drones.in_flight(drone):
                return None
            mission = self.phases.clock.at(due)
            row = self.db.add_command(
                "launch_scheduled", drone=drone, sysid=self.bindings.sysid_of(drone),
                status="pending", detail=f"{due:.3f} mission {mission:.3f}",
            )  # fmt: skip
            sch = Scheduled(drone, due, row.id, mission)
            self.pending[drone] = sch
        log.info("drone %d launch scheduled (%s)", drone, why)
        return sch

    def _resume(self) -> None:
        """After a restart: scheduled launches not yet sent are kept, shifted by the downtime
        so their spacing stays; none are kept after a STOP."""
        rows = [c for c in self.db.commands(kind="launch_scheduled") if c.status == "pending"]
        if self.stopping:
            for c in rows:
                self.db.finish_command(c.id, "cancelled", "STOP was in force at restart")
            return
        # a launch of a drone with a phase flown (a swap, a relaunch, a replacement) keeps its
        # phase: it is timed again on it once the vehicles are heard (soak N: a swap due
        # during the OCU's downtime, shifted by the downtime, left 340 s late and its ID was
        # away 1.57 rounds); the others keep their spacing, shifted by the downtime
        phased = {c.id for c in rows if c.drone is not None and self.phases.has_phase(c.drone)}
        dues = [_due(c.detail)[0] for c in rows if c.id not in phased]
        shift = max(0.0, self.clock() - min(dues)) if dues else 0.0
        for c in rows:
            if c.drone is None or c.drone not in self.bindings or c.drone in self.pending:
                self.db.finish_command(c.id, "cancelled", "not in the plan")
                continue
            if c.id in phased:
                self.pending[c.drone] = Scheduled(c.drone, math.inf, c.id)
                self._rephase[c.drone] = _due(c.detail)
            else:
                self.pending[c.drone] = Scheduled(c.drone, _due(c.detail)[0] + shift, c.id)

    def cancel(self, why: str, drones: list[int] | None = None) -> None:
        """Cancel scheduled launches, and launches being prepared right now (generation)."""
        with self.lock:
            targets = set(self.pending) | set(self.bindings.drones()) if drones is None else drones
            for d in targets:
                s = self.pending.pop(d, None)
                if s is not None:
                    self.db.finish_command(s.row, "cancelled", why)
                self._crossing_said.pop(d, None)
                self._generation[d] = self._generation.get(d, 0) + 1

    # -- running -----------------------------------------------------------------------------
    def tick(self) -> None:
        """Start the due launches (unless STOP or a launch hold is in force)."""
        now = self.clock()
        held = self.launch_hold() is not None  # scheduled launches wait in the queue
        with self.lock:
            self._retime(now)
            due = [s for s in self.pending.values() if s.due <= now]
            if self.stopping or held:
                due = []
            started: list[Scheduled] = []
            for s in sorted(due, key=lambda x: x.due):
                if self._waits_for(s, now):
                    self.pending[s.drone] = Scheduled(s.drone, now + 0.5, s.row)
                elif self._access_busy(s.drone, {x.drone for x in started} | self.launching, now):
                    self.pending[s.drone] = Scheduled(s.drone, now + 1.0, s.row)
                else:
                    del self.pending[s.drone]
                    self.launching.add(s.drone)
                    started.append(s)
            for d in list(self.launching):  # in progress until its agent has taken it on
                sent = self._sent.get(d)
                ended = sent is not None and now - sent > TAKEN_S and self.drones.state(d) in ENDED
                if self.drones.in_flight(d) or ended:
                    # (a launch its agent aborted, or that went to a pilot, before it was
                    # ever heard in flight is over too: else the drone stayed "launching",
                    # and was never launched again)
                    self.launching.discard(d)
                    self._sent.pop(d, None)
            self.access.watch({x.drone for x in started} | self.launching, now)
        for s in started:
            self._pool.submit(self._launch, s, self._generation.get(s.drone, 0))

    def _retime(self, now: float) -> None:
        """Each launch timed on the mission clock is due when that clock gets there: a stand-in
        slowed by a busy machine (or sped up again) moves its wall time. Before the vehicles'
        rate is measured too: the mission time now is their readings, and only the wall time
        ahead is guessed at the configured rate, a guess made again every tick (waiting for
        the rate, the soak's launch-all, sent a second after the OCU started, launched its
        first six drones on the configured x10 for x3.9 flown, up to 84 s off their phases,
        and the whole fleet's gap was 1.29 x the staggered theory)."""
        clock = self.phases.clock
        if not clock.reading:
            return  # (mission time is still the configured base, re-based at the first heard)
        for d, (was, was_m) in list(self._rephase.items()):  # kept across a restart
            del self._rephase[d]
            s = self.pending.get(d)
            if s is not None:
                due = self.phases.next_launch(d, now)
                # missed while the OCU was down, by a little: a round later at its next phase,
                # its ID's vertices would wait two rounds (soak Q: a swap whose launch the
                # second OCU kill cut short left a round late, its ID away 1.56 rounds, and
                # the pattern cut its neighbours' sorties after it); late by x, one and x.
                # Late on the mission clock: the wall due was reckoned at the rate when it was
                # scheduled, and the soak's swap for drone 2, due 12 mission seconds before
                # the restart, was judged not yet due by it and left a round late
                late_m = (now - was) * clock.rate
                if was_m is not None and clock.continuous:
                    late_m = clock.at(now) - was_m
                if 0.0 < late_m <= LATE_SHARE * self.phases.round_m(d):  # (as Phases.next_launch)
                    due = now
                self.pending[d] = replace(s, due=due, mission=clock.at(due))
        for d, s in self.pending.items():
            if s.mission is not None:
                due = clock.wall_of(s.mission, now)
                if abs(due - s.due) > 1e-3:
                    self.pending[d] = replace(s, due=due)

    def sent(self, drone: int, at: float) -> None:
        """The drone's MISSION_START was sent (accepted) at ``at``: on its launch legs from
        now, and no longer launching once its agent is heard in flight (or, TAKEN_S after,
        heard aborted or under a pilot)."""
        with self.lock:
            self._sent[drone] = at
            self.access.launched(drone, at)

    def _access_busy(self, drone: int, starting: set[int], now: float) -> bool:
        """Must the drone's launch wait (time division)? A drone whose launch/landing legs
        conflict with its own is on them, or (a launch off its pad) another drone is flying an
        own launch path too close to the one this launch would fly. (Under ``self.lock``.)"""
        if self.access.busy(drone, starting, now):
            return True
        sysid = self.bindings.sysid_of(drone)
        on_pad = self.site.on_pad(drone, sysid)
        if on_pad:
            self.access.flies_from_pad(drone)
            return False
        path = None if on_pad is None else self.site.path(drone, sysid)
        if path is None:
            return False  # no position: the launch fails its path check, saying so
        other = self.access.crossing(path, starting, now)
        if other is not None:
            cause = (
                f"launch of drone {drone} waits for drone {other}, whose own launch path (not "
                f"from its pad) passes within {path.requirement_m:.2f} m of the one this "
                "launch flies"
            )
            if self._crossing_said.get(drone) != cause:
                self.events.emit("warning", "launch_waits", cause, drone=drone)
            self._crossing_said[drone] = cause
            return True
        self._crossing_said.pop(drone, None)
        self.access.flies(path, now)
        return False

    def _takes_off_from(self, sysid: int, drone: int, start: np.ndarray | None) -> None:
        """Say where airframe ``sysid``'s launch takes off (None: its pad), so its takeoff and
        launch legs are judged from there; kept, so a restarted OCU judges them alike."""
        with self.lock:
            if start is None:
                self._origins.pop(sysid, None)
            else:
                self._origins[sysid] = (drone, float(start[0]), float(start[1]))
            kept = {str(k): list(v) for k, v in self._origins.items()}
            self.db.set_meta("launch_origins", json.dumps(kept))
        if self.bus is not None:
            origin = None if start is None else (float(start[0]), float(start[1]))
            self.bus.publish(LaunchFrom(sysid, drone, origin))

    def _restore_paths(self) -> None:
        """(start-up) The last launches off their pads may still be under way: their own paths
        stay time-divided until their agents say otherwise."""
        plan = self.planbook.mission.plan
        for sysid, (drone, x, y) in self._origins.items():
            if drone in self.bindings and self.bindings.sysid_of(drone) == sysid:
                self.access.flies(launch_path(plan, drone, np.array([x, y, 0.0])), self.clock())

    def announce_origins(self) -> None:
        """(start-up) Say again where the last launches off their pads took off."""
        with self.lock:
            kept = dict(self._origins)
        if self.bus is not None:
            for sysid, (drone, x, y) in kept.items():
                self.bus.publish(LaunchFrom(sysid, drone, (x, y)))

    def _waits_for(self, s: Scheduled, now: float) -> bool:
        """Does a due launch still wait for its agent (up to AGENT_WAIT_S: it starts after its
        autopilot, or was just restarted) or its GPS fix (up to FIX_WAIT_S)? Said once per
        cause; after the limit it is tried, and fails saying why."""
        sysid = self.bindings.sysid_of(s.drone)
        cause, limit = None, 0.0
        try:
            self.agents.require_agent(sysid, s.drone)
        except AgentSilent as exc:
            cause, limit = f"for its agent: {exc}", AGENT_WAIT_S
        if cause is None and self.preflight is not None and self.preflight.pending(sysid):
            cause, limit = f"for airframe {sysid}'s preflight check", PREFLIGHT_WAIT_S
        if cause is None and self.site.position(sysid) is None:
            cause = f"for airframe {sysid}'s 3-D GPS fix (its launch path is judged from it)"
            limit = FIX_WAIT_S
        if cause is None:
            self._waits.pop(s.drone, None)
            return False
        since, said = self._waits.get(s.drone, (now, ""))
        if now - since >= limit:
            self._waits.pop(s.drone, None)
            return False
        if said != cause:
            self.events.emit(
                "warning", "launch_waits",
                f"launch of drone {s.drone} waits up to {limit:g} s {cause}", drone=s.drone,
            )  # fmt: skip
        self._waits[s.drone] = (since, cause)
        return True

    def _launch(self, s: Scheduled, generation: int) -> None:
        drone = s.drone
        try:
            if self.drones.in_flight(drone):
                self.db.finish_command(s.row, "cancelled", "already in flight")
                return
            sysid = self.bindings.sysid_of(drone)
            if self.preflight is not None:  # refused: raises, saying every difference
                self.preflight.require(sysid)
            path = self.site.check(drone, sysid)
            with self.lock:
                self.access.flies(path, self.clock())
            self.phases.launched(drone, sysid, self.clock(), path.seconds)
            start = None if path.from_pad else np.array(path.start)
            if self.fences is not None:  # not read back exactly: raises, saying which point
                self.fences.upload(sysid, drone, start=start)
            self._takes_off_from(sysid, drone, start)
            self.agents.prepare(drone)
            with self.lock:  # a STOP during the preparation wins
                if self.stopping or self._generation.get(drone, 0) != generation:
                    self.db.finish_command(s.row, "cancelled", "stopped before launch")
                    self.launching.discard(drone)
                    return
            self.agents.command(drone, "launch", LAUNCH)
            self.sent(drone, self.clock())
            self.db.finish_command(s.row, "accepted", "launched")
        except Exception as exc:  # a thread pool swallows what is not caught here
            if self.closed:
                return  # the service stopped under it (its database is closed)
            if isinstance(exc, OcuError):
                reason = str(exc)
            else:
                log.exception("launch of drone %d", drone)
                reason = f"drone {drone}: internal error {type(exc).__name__}: {exc} (see the log)"
            self.db.finish_command(s.row, "failed", reason)
            self.events.emit("alarm", "launch_failed", reason, drone=drone)
            with self.lock:
                self.launching.discard(drone)
            if self.on_failed is not None:
                self.on_failed(drone, reason)
