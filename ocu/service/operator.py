"""The operator's commands (Algorithm 1, steps 5, 7 and 9): launch, stop, land now, return now,
replace. What they schedule runs in the :mod:`launch queue <ocu.service.launch_queue>`.

- **launch** all: every drone at its instant of the plan's launch schedule (and STOP-all ends);
  some: those at once. Refused while the plan fails its certificate or launches are held.
- **stop**: every drone lands at its pad at its next pass home; nothing relaunches.
- **land now** / **return now**: at once, where it is / straight home; the drones are held.
- **replace**: a spare airframe takes a lost drone's ID (its launch path checked from where it
  stands) and is launched.

Each answer says, per drone, what its agent answered; a command no drone carried out is the
caller's to report (the API answers 502).
"""

from __future__ import annotations

import logging
from concurrent.futures import Executor

from firmware_rules import LAND_NOW, RETURN_NOW, STOP
from ocu.errors import CommandRefused, Conflict
from ocu.fleet.fleet import Fleet
from ocu.service.agents import AgentLink
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.launch_queue import LaunchQueue, Scheduled
from ocu.service.launch_site import LaunchSite
from ocu.service.planbook import PlanBook

log = logging.getLogger("ocu.operator")

EARLY_PREPARE_S = 2.0  #: a launch due later than this is prepared at once (problems show early)


class Operator:
    def __init__(
        self, *, queue: LaunchQueue, agents: AgentLink, bindings: Bindings, fleet: Fleet,
        planbook: PlanBook, events: EventLog, site: LaunchSite, prep_pool: Executor,
        cmd_pool: Executor,
    ) -> None:  # fmt: skip
        self.queue, self.agents, self.bindings, self.fleet = queue, agents, bindings, fleet
        self.planbook, self.events, self.site = planbook, events, site
        self._prep_pool, self._cmd_pool = prep_pool, cmd_pool

    def launch(
        self, drones: list[int] | None = None, *, on_schedule: bool = False
    ) -> list[Scheduled]:
        """Step 5: launch every drone on the plan's schedule, or the given ones at once (on
        their own slots of the schedule with ``on_schedule``: a cell launched by itself)."""
        mission = self.planbook.mission
        if not mission.report.ok:
            raise Conflict("the plan fails its certificate: nothing is launched")
        held = self.queue.launch_hold()
        if held is not None:
            raise Conflict(f"{held}: nothing is launched")
        q = self.queue
        now = q.clock()
        wall = q.phases.clock.wall_s  # the schedule's mission seconds, at the vehicles' rate
        with q.lock:
            if drones is None:
                q.set_stopping(False)  # only launch-all ends a STOP-all
                if not any(q.drones.in_flight(d) for d in self.bindings.drones()):
                    q.db.set_meta("epoch", str(now))  # the phase every relaunch keeps
                todo = [(s.drone, now + wall(s.launch_s)) for s in mission.schedule.slots]
            elif on_schedule:
                chosen = set(drones)
                slots = [s for s in mission.schedule.slots if s.drone in chosen]
                first = min((s.launch_s for s in slots), default=0.0)
                todo = [(s.drone, now + wall(s.launch_s - first)) for s in slots]
            else:
                todo = [(d, now) for d in drones]
            q.release(drones)
            out = [s for d, due in todo if (s := q.schedule(d, due, "operator")) is not None]
        self.events.emit(
            "info", "launch", f"launching {len(out)} drones on the schedule",
            data={"drones": [s.drone for s in out]},
        )  # fmt: skip
        for s in out:
            if s.due - now > EARLY_PREPARE_S:
                self.queue.prepare_ahead(s.drone)
        return out

    def stop(self, drones: list[int] | None = None) -> dict[int, str]:
        """Step 9: every drone lands at its pad on its next pass home; nothing relaunches."""
        with self.queue.lock:
            if drones is None:
                self.queue.set_stopping(True)
            self._recall("STOP", drones)
        return self._each(drones, "stop", STOP)

    def land_now(self, drones: list[int] | None = None) -> dict[int, str]:
        self._recall("land now", drones)
        return self._each(drones, "land_now", LAND_NOW)

    def return_now(self, drones: list[int] | None = None) -> dict[int, str]:
        self._recall("return now", drones)
        return self._each(drones, "return_now", RETURN_NOW)

    def _recall(self, why: str, drones: list[int] | None) -> None:
        with self.queue.lock:
            self.queue.cancel(why, drones)
            self.queue.hold(drones)

    def _each(self, drones: list[int] | None, kind: str, command: int) -> dict[int, str]:
        """Send ``command`` to the drones (None: every one that may be flying or is being
        launched; a drone whose state this OCU has not heard yet is one that may be flying)."""
        q = self.queue
        if drones is None:
            targets = [
                d for d in self.bindings.drones() if q.drones.may_be_flying(d) or d in q.launching
            ]
        else:
            targets = drones

        def one(d: int) -> tuple[int, str]:
            try:
                return d, self.agents.command(d, kind, command)
            except CommandRefused as exc:
                self.events.emit("alarm", f"{kind}_failed", str(exc), drone=d)
                return d, f"failed: {exc}"

        return dict(self._cmd_pool.map(one, targets))

    def replace(self, drone: int, sysid: int) -> None:
        """Step 7: bind airframe ``sysid`` to drone ``drone`` (a lost drone's ID) and launch."""
        other = self.bindings.drone_of(sysid)
        if other is not None and other != drone:
            raise Conflict(f"airframe {sysid} already flies drone {other}")
        af = self.fleet.get(sysid)
        if af is None or af.lost:
            raise Conflict(f"airframe {sysid} is not heard from: it cannot replace drone {drone}")
        old = self.bindings.sysid_of(drone)
        old_af = self.fleet.get(old)
        if old_af is not None and not old_af.lost and self.queue.drones.in_flight(drone):
            raise Conflict(
                f"drone {drone} (airframe {old}) is still flying and heard: land it "
                "(return-now or land-now) before replacing it"
            )
        path = self.site.check(drone, sysid, spare=True)  # a spare launches where it stands
        with self.queue.lock:
            self.bindings.bind(drone, sysid)  # first: a spare taken meanwhile cancels nothing
            self.queue.cancel("replaced", [drone])
            self.queue.release([drone])
        now = self.queue.clock()
        # at the lost drone's phase (the stagger holds), unless nothing flies yet
        flying = self.queue.db.get_meta("epoch") is not None
        due = self.queue.next_phase(drone, now, access_s=path.seconds) if flying else now
        when = f"launching in {self.queue.mission_s(due - now):.0f} s, at its phase"
        self.events.emit(
            "warning", "replace",
            f"drone {drone}: airframe {sysid} replaces airframe {old}, {when}; "
            f"{path.describe()}", drone=drone, sysid=sysid,
            data={"launch_path_min_m": None if path.from_pad else round(path.min_m, 3),
                  "due_in_s": round(self.queue.mission_s(due - now), 1)},
        )  # fmt: skip
        self.queue.schedule(drone, due, "replacement")
