"""Algorithm 1 in the service: prepare, launch on the schedule, replace, recharge, stop.

Step 5 launches drones at the plan's launch instants (time division at the maintenance site:
drones whose launch/landing legs conflict are never on them at once); step 6 the agents fly;
step 7 ``replace`` binds a spare airframe to a lost drone's ID and launches it; step 8 landed
drones are recharged and relaunched at their phase when persistent flying is on; step 9 STOP
lets every drone land at its next pass home.

Scheduled launches are persisted with their due time, so a restarted OCU finishes a schedule
(shifted by its downtime, keeping the spacing) without launching anything twice; STOP cancels
them for good. A drone the operator stopped or recalled is on hold: persistent flying does not
relaunch it until the operator launches it again. One table push at a time per airframe.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentState
from ocu.errors import AgentSilent, CommandRefused, Conflict, OcuError
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.agents import AgentLink
from ocu.service.events import EventLog
from ocu.service.launch_site import LaunchSite
from ocu.service.maintenance import Recharger
from ocu.service.planbook import PlanBook
from ocu.store import Database

log = logging.getLogger("ocu.controller")

LAUNCH = mavlink.MAV_CMD_MISSION_START
STOP = mavlink.MAV_CMD_DO_LAND_START
RETURN_NOW = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
LAND_NOW = mavlink.MAV_CMD_NAV_LAND
AIRBORNE = {s.label for s in AgentState if s.airborne} | {
    AgentState.WAITING_GPS.label,
    AgentState.ARMING.label,
}
RECHARGE_RETRY_S = 30.0  #: ask the maintenance site again if the battery has not filled
AGENT_WAIT_S = 30.0  #: wall seconds a due launch waits for a drone's agent to be heard
FIX_WAIT_S = 120.0  #: wall seconds a due launch waits for its airframe's 3-D GPS fix


@dataclass(frozen=True, slots=True)
class Scheduled:
    drone: int
    due: float  #: wall-clock time of the launch
    row: int  #: its command row in the database


class Controller:
    def __init__(
        self,
        *,
        hub: LinkHub,
        fleet: Fleet,
        planbook: PlanBook,
        db: Database,
        events: EventLog,
        recharger: Recharger,
        persistent: bool,
        bindings: dict[int, int],
        time_scale: float = 1.0,
        launch_hold: Callable[[], str | None] = lambda: None,
    ) -> None:
        self.hub, self.fleet, self.planbook, self.db, self.events = hub, fleet, planbook, db, events
        self.recharger = recharger
        self.launch_hold = launch_hold  #: why launches are held now (None: they are not)
        self.time_scale = time_scale  #: mission seconds per wall second
        self.persistent = persistent
        self._bindings = dict(bindings)
        self._lock = threading.RLock()
        # preparations can take seconds; emergency commands must never wait behind them
        self._prep_pool = ThreadPoolExecutor(max_workers=16, thread_name_prefix="ocu-prep")
        self._cmd_pool = ThreadPoolExecutor(max_workers=16, thread_name_prefix="ocu-cmd")
        self.agents = AgentLink(
            hub=hub,
            fleet=fleet,
            planbook=planbook,
            db=db,
            events=events,
            sysid_of=self.sysid_of,
            bindings=self.bindings,
            pool=self._prep_pool,
        )
        self.site = LaunchSite(fleet=fleet, planbook=planbook)
        self._pending: dict[int, Scheduled] = {}
        self._launching: set[int] = set()
        self._waits: dict[int, tuple[float, str]] = {}  #: drone -> (since, for what) it waits
        self._off_pad_said: set[int] = set()  #: drones held off their pads, alarm raised
        self._closed = False
        self._generation: dict[int, int] = {}  #: bumped by stop: cancels launches in flight
        self._recharging: dict[int, float] = {}
        self._launched_at: dict[int, float] = {}
        self.stopping = db.get_meta("stopping") == "1"
        self._hold: set[int] = set(json.loads(db.get_meta("hold") or "[]"))
        self._resume()

    # -- bindings ----------------------------------------------------------------------------
    def sysid_of(self, drone: int) -> int:
        return self._bindings[drone]

    def drone_of(self, sysid: int) -> int | None:
        for d, s in self._bindings.items():
            if s == sysid:
                return d
        return None

    def bindings(self) -> dict[int, int]:
        return dict(self._bindings)

    def state_of(self, drone: int) -> str:
        af = self.fleet.get(self.sysid_of(drone))
        return af.agent.state if af is not None else "unknown"

    def airborne(self, drone: int) -> bool:
        return self.state_of(drone) in AIRBORNE

    def reset(self, bindings: dict[int, int]) -> None:
        """A new plan: new bindings; every scheduled launch, hold and phase is forgotten."""
        with self._lock:
            self._cancel_pending("a new plan was made")
            self._bindings = dict(bindings)
            self._hold.clear()
            self._save_hold()
            self._recharging.clear()
            self.stopping = False
            self.db.set_meta("stopping", "0")
            self.db.set_meta("epoch", "")

    def _schedule(self, drone: int, due: float, why: str) -> Scheduled | None:
        """Queue a launch (persisted); never twice for one drone."""
        with self._lock:
            if drone in self._pending or drone in self._launching or self.airborne(drone):
                return None
            row = self.db.add_command(
                "launch_scheduled",
                drone=drone,
                sysid=self.sysid_of(drone),
                status="pending",
                detail=f"{due:.3f}",
            )
            sch = Scheduled(drone, due, row.id)
            self._pending[drone] = sch
        log.info("drone %d launch scheduled (%s)", drone, why)
        return sch

    def launch(self, drones: list[int] | None = None) -> list[Scheduled]:
        """Step 5: launch every drone on the plan's schedule, or the given ones at once."""
        mission = self.planbook.mission
        if not mission.report.ok:
            raise Conflict("the plan fails its certificate: nothing is launched")
        held = self.launch_hold()
        if held is not None:
            raise Conflict(f"{held}: nothing is launched")
        now = time.time()
        with self._lock:
            if drones is None:
                self.stopping = False  # only launch-all ends a STOP-all
                self.db.set_meta("stopping", "0")
                self._hold.clear()
                if not any(self.airborne(d) for d in self._bindings):
                    self.db.set_meta("epoch", str(now))
                todo = [
                    (s.drone, now + s.launch_s / self.time_scale) for s in mission.schedule.slots
                ]
            else:
                self._hold.difference_update(drones)
                todo = [(d, now) for d in drones]
            self._save_hold()
            out = [s for d, due in todo if (s := self._schedule(d, due, "operator")) is not None]
        self.events.emit(
            "info",
            "launch",
            f"launching {len(out)} drones on the schedule",
            data={"drones": [s.drone for s in out]},
        )
        for s in out:
            if s.due - now > 2.0:  # prepare early so a problem shows before the launch instant
                self._prep_pool.submit(self._prepare_quietly, s.drone)
        return out

    def _prepare_quietly(self, drone: int) -> None:
        try:
            self.agents.prepare(drone, quiet=True)
        except OcuError as exc:
            log.info("early preparation of drone %d failed (%s); retried at launch", drone, exc)
        except Exception:
            log.exception("early preparation of drone %d; retried at launch", drone)

    def _resume(self) -> None:
        """After a restart: scheduled launches not yet sent are kept, shifted by the downtime
        so their spacing stays; none are kept after a STOP."""
        rows = [c for c in self.db.commands(kind="launch_scheduled") if c.status == "pending"]
        if self.stopping:
            for c in rows:
                self.db.finish_command(c.id, "cancelled", "STOP was in force at restart")
            return
        now = time.time()
        dues = [float(c.detail) for c in rows]
        shift = max(0.0, now - min(dues)) if dues else 0.0
        for c in rows:
            if c.drone is None or c.drone not in self._bindings or c.drone in self._pending:
                self.db.finish_command(c.id, "cancelled", "not in the plan")
                continue
            self._pending[c.drone] = Scheduled(c.drone, float(c.detail) + shift, c.id)

    def _cancel_pending(self, why: str, drones: list[int] | None = None) -> None:
        """Cancel scheduled launches, and launches being prepared right now (generation)."""
        with self._lock:
            for d in set(self._pending) | set(self._bindings) if drones is None else drones:
                s = self._pending.pop(d, None)
                if s is not None:
                    self.db.finish_command(s.row, "cancelled", why)
                self._generation[d] = self._generation.get(d, 0) + 1

    def tick(self) -> None:
        """Run due launches; recharge and relaunch landed drones (persistent flying)."""
        now = time.time()
        held = self.launch_hold() is not None  # scheduled launches wait in the queue
        with self._lock:
            due = (
                [] if self.stopping or held else [s for s in self._pending.values() if s.due <= now]
            )
            due.sort(key=lambda x: x.due)
            started: list[Scheduled] = []
            for s in due:
                if self._launch_waits(s, now):
                    self._pending[s.drone] = Scheduled(s.drone, now + 0.5, s.row)
                    continue
                if self._access_busy(s.drone, started):
                    # a drone whose launch/landing legs conflict is on them: wait (time division)
                    self._pending[s.drone] = Scheduled(s.drone, now + 1.0, s.row)
                    continue
                del self._pending[s.drone]
                self._launching.add(s.drone)
                started.append(s)
            due = started
        for s in due:
            self._prep_pool.submit(self._launch_now, s, self._generation.get(s.drone, 0))
        self._settle_launching()
        if self.persistent and not self.stopping and not held:
            self._relaunch_landed(now)

    def _launch_waits(self, s: Scheduled, now: float) -> bool:
        """A due launch waits, said once per cause, for what it needs first: the drone's agent
        heard (it starts after its autopilot, or was just restarted: up to AGENT_WAIT_S) and
        its airframe's 3-D GPS fix (its launch path is judged from where it stands: up to
        FIX_WAIT_S). Then it is tried, and fails saying why."""
        sysid = self._bindings[s.drone]
        cause, limit = None, 0.0
        try:
            self.agents.require_agent(sysid, s.drone)
        except AgentSilent as exc:
            cause, limit = f"for its agent: {exc}", AGENT_WAIT_S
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

    def _conflicts(self) -> dict[int, set[int]]:
        """Drone -> drones whose launch/landing legs conflict with its own (this plan)."""
        mission = self.planbook.mission
        if getattr(self, "_conflicts_for", None) is not mission:
            table: dict[int, set[int]] = {}
            for a, b in mission.clearance.access_conflicts():
                table.setdefault(a, set()).add(b)
                table.setdefault(b, set()).add(a)
            self._conflicts_for, self._conflict_table = mission, table
        return self._conflict_table

    def _access_busy(self, drone: int, starting: list[Scheduled]) -> bool:
        """Is a drone that conflicts with ``drone`` taking off, landing or about to launch?"""
        others = self._conflicts().get(drone, set())
        if not others:
            return False
        busy = {
            AgentState.WAITING_GPS.label,
            AgentState.ARMING.label,
            AgentState.TAKING_OFF.label,
            AgentState.RETURNING.label,
            AgentState.LANDING.label,
        }
        now = time.time()
        access = {x.drone: x.access_s for x in self.planbook.mission.schedule.slots}
        return any(
            o in self._launching
            or self.state_of(o) in busy
            or any(x.drone == o for x in starting)
            or now - self._launched_at.get(o, -1e18) < access.get(o, 0.0) / self.time_scale + 1.0
            for o in others
        )

    def _launch_now(self, s: Scheduled, generation: int) -> None:
        drone = s.drone
        try:
            if self.airborne(drone):
                self.db.finish_command(s.row, "cancelled", "already airborne")
                return
            self.site.check(drone, self._bindings[drone])
            self.agents.prepare(drone)
            with self._lock:  # a STOP during the preparation wins
                if self.stopping or self._generation.get(drone, 0) != generation:
                    self.db.finish_command(s.row, "cancelled", "stopped before launch")
                    self._launching.discard(drone)
                    return
            self.agents.command(drone, "launch", LAUNCH)
            self._launched_at[drone] = time.time()  # on its launch legs for its access time
            self.db.finish_command(s.row, "accepted", "launched")
        except Exception as exc:  # a thread pool swallows what is not caught here
            if self._closed:
                return  # the service stopped under it (its database is closed)
            if isinstance(exc, OcuError):
                reason = str(exc)
            else:
                log.exception("launch of drone %d", drone)
                reason = f"drone {drone}: internal error {type(exc).__name__}: {exc} (see the log)"
            self.db.finish_command(s.row, "failed", reason)
            self.events.emit("alarm", "launch_failed", reason, drone=drone)
            with self._lock:
                self._launching.discard(drone)

    def _settle_launching(self) -> None:
        """A launch is in progress until the agent leaves the ground."""
        with self._lock:
            for d in list(self._launching):
                if self.airborne(d):
                    self._launching.discard(d)

    def _relaunch_landed(self, now: float) -> None:
        for d, sysid in self._bindings.items():
            af = self.fleet.get(sysid)
            if af is None or af.lost or af.agent.state != AgentState.LANDED.label:
                continue
            with self._lock:
                if d in self._pending or d in self._launching or d in self._hold:
                    continue
            if not self._landed_on_its_pad(d, sysid):
                continue
            asked = self._recharging.get(d)
            if asked is None or now - asked > RECHARGE_RETRY_S / self.time_scale:
                self._recharging[d] = now
                self._cmd_pool.submit(self._recharge, d, sysid)
                continue
            if (af.battery_pct or 0) >= 95:
                self._recharging.pop(d, None)
                due = self._next_phase(d, now)
                if self._schedule(d, due, "relaunch after recharge") is not None:
                    self.events.emit(
                        "info",
                        "relaunch",
                        f"drone {d} relaunches in {due - now:.0f} s, at its phase",
                        drone=d,
                        sysid=sysid,
                    )

    def _landed_on_its_pad(self, drone: int, sysid: int) -> bool:
        """Persistent flying relaunches a drone only from its certified pad. One that landed
        anywhere else (land-now, a failsafe, a pilot, a forged command) is held, said once,
        until the operator launches it again (its path is then checked)."""
        away = self.site.away_from_pad_m(drone, sysid)
        if away is None:
            return False  # not known yet: asked again next tick
        if away == 0.0:
            self._off_pad_said.discard(drone)
            return True
        with self._lock:
            self._hold.add(drone)
            self._save_hold()
        if drone not in self._off_pad_said:
            self._off_pad_said.add(drone)
            self.events.emit(
                "alarm", "landed_off_pad",
                f"drone {drone} (airframe {sysid}) landed {away:.0f} m from its pad: it is not "
                f"relaunched from there (no certified path). Carry it to its pad "
                f"({self.site.pad_text(drone)}) and launch it", drone=drone, sysid=sysid,
            )  # fmt: skip
        return False

    def _recharge(self, drone: int, sysid: int) -> None:
        try:
            done = self.recharger.recharge(sysid)
        except Exception as exc:
            log.exception("recharge of airframe %d", sysid)
            self.events.emit(
                "warning", "recharge", f"drone {drone} (airframe {sysid}): recharge failed: {exc}",
                drone=drone, sysid=sysid,
            )  # fmt: skip
            return
        if done:
            self.events.emit(
                "info",
                "recharge",
                f"drone {drone} (airframe {sysid}) recharged at the maintenance site",
                drone=drone,
                sysid=sysid,
            )

    def _next_phase(self, drone: int, now: float) -> float:
        """The next launch instant that puts the drone back at its scheduled phase."""
        mission = self.planbook.mission
        slot = next(s for s in mission.schedule.slots if s.drone == drone)
        period = float(mission.schedule.round_s[drone])
        epoch = float(self.db.get_meta("epoch") or now)
        scale = self.time_scale
        k = max(0.0, (now - epoch - slot.launch_s / scale) / (period / scale))
        return epoch + (slot.launch_s + period * float(int(k) + 1)) / scale

    def _save_hold(self) -> None:
        self.db.set_meta("hold", json.dumps(sorted(self._hold)))

    def stop(self, drones: list[int] | None = None) -> dict[int, str]:
        """Step 9: every drone lands at its pad on its next pass home; nothing relaunches."""
        with self._lock:
            if drones is None:
                self.stopping = True
                self.db.set_meta("stopping", "1")
            self._cancel_pending("STOP", drones)
            self._hold.update(self._bindings if drones is None else drones)
            self._save_hold()
            targets = None if drones is None else drones
        return self._each(targets, "stop", STOP)

    def land_now(self, drones: list[int] | None = None) -> dict[int, str]:
        with self._lock:
            self._cancel_pending("land now", drones)
            self._hold.update(self._bindings if drones is None else drones)
            self._save_hold()
        return self._each(drones, "land_now", LAND_NOW)

    def return_now(self, drones: list[int] | None = None) -> dict[int, str]:
        with self._lock:
            self._cancel_pending("return now", drones)
            self._hold.update(self._bindings if drones is None else drones)
            self._save_hold()
        return self._each(drones, "return_now", RETURN_NOW)

    def _each(self, drones: list[int] | None, kind: str, command: int) -> dict[int, str]:
        if drones is None:  # all: the ones in the air (or launching)
            targets = [d for d in self._bindings if self.airborne(d) or d in self._launching]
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
        if sysid in self._bindings.values() and self.drone_of(sysid) != drone:
            raise Conflict(f"airframe {sysid} already flies drone {self.drone_of(sysid)}")
        af = self.fleet.get(sysid)
        if af is None or af.lost:
            raise Conflict(f"airframe {sysid} is not heard from: it cannot replace drone {drone}")
        old = self._bindings.get(drone)
        old_af = self.fleet.get(old) if old is not None else None
        if old_af is not None and not old_af.lost and self.airborne(drone):
            raise Conflict(
                f"drone {drone} (airframe {old}) is still flying and heard: land it "
                "(return-now or land-now) before replacing it"
            )
        path = self.site.check(drone, sysid, spare=True)  # a spare launches where it stands
        with self._lock:
            self._cancel_pending("replaced", [drone])
            self._bindings[drone] = sysid
            self._hold.discard(drone)
            self._save_hold()
        self.db.bind(drone, sysid)
        self.events.emit(
            "warning",
            "replace",
            f"drone {drone}: airframe {sysid} replaces airframe {old}; {path.describe()}",
            drone=drone,
            sysid=sysid,
            data={"launch_path_min_m": None if path.from_pad else round(path.min_m, 3)},
        )
        self._schedule(drone, time.time(), "replacement")

    def close(self) -> None:
        self._closed = True  # a launch still running in the pool ends quietly
        self._prep_pool.shutdown(wait=False, cancel_futures=True)
        self._cmd_pool.shutdown(wait=False, cancel_futures=True)
