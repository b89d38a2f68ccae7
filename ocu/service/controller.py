"""Algorithm 1 in the service: prepare, launch on the schedule, replace, recharge, stop.

Step 5 launches drones at the plan's launch instants (time division at the maintenance site:
drones whose launch/landing legs conflict are never on them at once); step 6 the agents fly;
step 7 ``replace`` binds a spare airframe to a lost drone's ID and launches it; step 8 landed
drones are recharged and relaunched at their phase when persistent flying is on; step 9 STOP
lets every drone land at its next pass home. Scheduled launches are persisted with their due
time, so a restarted OCU finishes a schedule without launching anything twice.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentState
from ocu.errors import OcuError
from ocu.fleet.fleet import AGENT, Fleet
from ocu.link.command import CommandError, command_long, result_name, set_param
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, MissionPushError, push_and_verify
from ocu.planning.waypoint_table import waypoint_table
from ocu.service.events import EventLog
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


class CommandRefused(OcuError):
    """A drone refused or did not answer a command (the reason says which and why)."""


@dataclass(frozen=True, slots=True)
class Scheduled:
    drone: int
    due: float  #: wall-clock time of the launch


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
    ) -> None:
        self.hub, self.fleet, self.planbook, self.db, self.events = hub, fleet, planbook, db, events
        self.recharger = recharger
        self.time_scale = time_scale  #: mission seconds per wall second
        self.persistent = persistent
        self._bindings = dict(bindings)
        self._lock = threading.RLock()
        self._pool = ThreadPoolExecutor(max_workers=16, thread_name_prefix="ocu-cmd")
        self._pending: dict[int, Scheduled] = {}
        self._recharging: dict[int, float] = {}
        self.stopping = db.get_meta("stopping") == "1"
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

    # -- step 1-4 -> the drones: identity and table -----------------------------------------
    def _table_items(self) -> list[Item]:
        table = waypoint_table(self.planbook.mission.plan)
        return [Item(seq=t.seq, lat=t.lat, lon=t.lon, alt=t.alt) for t in table.items]

    def prepare(self, drone: int) -> float:
        """Give the agent of ``drone`` its identity (parameters) and the table, verified."""
        plan = self.planbook.mission.plan
        cell, swarm_id = plan.cell_of(drone)
        sysid = self.sysid_of(drone)
        base = sum(c.n for c in plan.cells[: cell.index])
        params = {
            "SWARM_ID": swarm_id,
            "SWARM_K": cell.k,
            "SWARM_N": cell.n,
            "SWARM_VBASE": base,
            "SWARM_VTOTAL": sum(c.n for c in plan.cells),
            "SWARM_DBASE": cell.first_drone,
        }
        t0 = time.monotonic()
        try:
            for name, value in params.items():
                set_param(self.hub, sysid, AGENT, name, float(value))
            push_and_verify(self.hub, sysid, AGENT, self._table_items())
        except (CommandError, MissionPushError) as exc:
            self.events.emit(
                "alarm",
                "prepare_failed",
                f"drone {drone} (airframe {sysid}): {exc}",
                drone=drone,
                sysid=sysid,
            )
            raise
        return time.monotonic() - t0

    def push_table_to_all(self) -> dict[int, str]:
        """Push the current table to every bound airframe heard from (after an edit)."""
        items = self._table_items()
        targets = [(d, s) for d, s in self._bindings.items() if self.fleet.get(s) is not None]

        def push(ds: tuple[int, int]) -> tuple[int, str]:
            d, s = ds
            try:
                secs = push_and_verify(self.hub, s, AGENT, items)
                return d, f"ok in {secs * 1e3:.0f} ms"
            except MissionPushError as exc:
                self.events.emit("alarm", "push_failed", str(exc), drone=d, sysid=s)
                return d, f"failed: {exc.reason}"

        results = dict(self._pool.map(push, targets))
        ok = sum(1 for r in results.values() if r.startswith("ok"))
        self.events.emit(
            "info" if ok == len(results) else "warning",
            "table_pushed",
            f"waypoint table pushed to {ok}/{len(results)} drones",
            data={"results": {str(k): v for k, v in results.items()}},
        )
        return results

    # -- commands ----------------------------------------------------------------------------
    def _command(self, drone: int, kind: str, command: int) -> str:
        sysid = self.sysid_of(drone)
        rec = self.db.add_command(kind, drone=drone, sysid=sysid)
        try:
            result = command_long(self.hub, sysid, AGENT, command)
        except CommandError as exc:
            self.db.finish_command(rec.id, "failed", str(exc))
            raise CommandRefused(f"drone {drone} (airframe {sysid}): {exc}") from None
        name = result_name(result)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self.db.finish_command(rec.id, "failed", name)
            raise CommandRefused(f"drone {drone} (airframe {sysid}) answered {kind} with {name}")
        self.db.finish_command(rec.id, "accepted", name)
        self.events.emit(
            "info",
            kind,
            f"drone {drone} (airframe {sysid}): {kind} accepted",
            drone=drone,
            sysid=sysid,
        )
        return name

    def launch(self, drones: list[int] | None = None) -> list[Scheduled]:
        """Step 5: launch drones on the plan's schedule (all, or the given ones at once)."""
        mission = self.planbook.mission
        if not mission.report.ok:
            raise OcuError("the plan fails its certificate: nothing is launched")
        now = time.time()
        with self._lock:
            self.stopping = False
            self.db.set_meta("stopping", "0")
            if drones is None:
                todo = [
                    (s.drone, now + s.launch_s / self.time_scale) for s in mission.schedule.slots
                ]
                if self.db.get_meta("epoch") is None or not any(
                    self.airborne(d) for d in self._bindings
                ):
                    self.db.set_meta("epoch", str(now))
            else:
                todo = [(d, now) for d in drones]
            out = []
            for d, due in todo:
                if d in self._pending or self.airborne(d):
                    continue  # never twice
                sch = Scheduled(d, due)
                self._pending[d] = sch
                self.db.add_command(
                    "launch_scheduled",
                    drone=d,
                    sysid=self.sysid_of(d),
                    status="pending",
                    detail=f"{due:.3f}",
                )
                out.append(sch)
        self.events.emit(
            "info",
            "launch",
            f"launching {len(out)} drones on the schedule",
            data={"drones": [s.drone for s in out]},
        )
        for s in out:
            self._pool.submit(self._prepare_quietly, s.drone)
        return out

    def _prepare_quietly(self, drone: int) -> None:
        # a failure is reported; the launch at its due time retries the preparation
        with contextlib.suppress(CommandError, MissionPushError):
            self.prepare(drone)

    def _resume(self) -> None:
        """After a restart: scheduled launches not yet sent are kept (never sent twice)."""
        done = {c.drone for c in self.db.commands(kind="launch") if c.status == "accepted"}
        for c in self.db.commands(kind="launch_scheduled"):
            if c.status == "pending" and c.drone is not None and c.drone not in self._pending:
                if c.drone in done and any(
                    x.at > c.at for x in self.db.commands(kind="launch") if x.drone == c.drone
                ):
                    continue
                self._pending[c.drone] = Scheduled(c.drone, float(c.detail))

    def tick(self) -> None:
        """Run due launches; recharge and relaunch landed drones (persistent flying)."""
        now = time.time()
        with self._lock:
            due = [s for s in self._pending.values() if s.due <= now]
        for s in due:
            with self._lock:
                self._pending.pop(s.drone, None)
            self._pool.submit(self._launch_now, s.drone)
        if self.persistent and not self.stopping:
            self._relaunch_landed(now)

    def _launch_now(self, drone: int) -> None:
        try:
            if self.airborne(drone):
                return
            self.prepare(drone)
            self._command(drone, "launch", LAUNCH)
            self._mark_scheduled_done(drone)
        except OcuError as exc:
            self.events.emit("alarm", "launch_failed", str(exc), drone=drone)

    def _mark_scheduled_done(self, drone: int) -> None:
        for c in self.db.commands(kind="launch_scheduled"):
            if c.drone == drone and c.status == "pending":
                self.db.finish_command(c.id, "accepted", "launched")

    def _relaunch_landed(self, now: float) -> None:
        for d, sysid in self._bindings.items():
            af = self.fleet.get(sysid)
            if af is None or af.lost or af.agent.state != AgentState.LANDED.label:
                continue
            if d in self._pending:
                continue
            started = self._recharging.get(d)
            if started is None:
                self._recharging[d] = now
                if self.recharger.recharge(sysid):
                    self.events.emit(
                        "info",
                        "recharge",
                        f"drone {d} (airframe {sysid}) recharged at the maintenance site",
                        drone=d,
                        sysid=sysid,
                    )
                continue
            if (af.battery_pct or 0) >= 95:
                self._recharging.pop(d, None)
                due = self._next_phase(d, now)
                with self._lock:
                    self._pending[d] = Scheduled(d, due)
                self.db.add_command(
                    "launch_scheduled", drone=d, sysid=sysid, status="pending", detail=f"{due:.3f}"
                )
                self.events.emit(
                    "info",
                    "relaunch",
                    f"drone {d} relaunches in {due - now:.0f} s, at its phase",
                    drone=d,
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

    def stop(self, drones: list[int] | None = None) -> dict[int, str]:
        """Step 9: every drone lands at its pad on its next pass home; nothing relaunches."""
        with self._lock:
            if drones is None:
                self.stopping = True
                self.db.set_meta("stopping", "1")
                self._pending.clear()
            else:
                for d in drones:
                    self._pending.pop(d, None)
        return self._each(drones, "stop", STOP, only_airborne=True)

    def land_now(self, drones: list[int] | None = None) -> dict[int, str]:
        return self._each(drones, "land_now", LAND_NOW, only_airborne=True)

    def return_now(self, drones: list[int] | None = None) -> dict[int, str]:
        return self._each(drones, "return_now", RETURN_NOW, only_airborne=True)

    def _each(
        self, drones: list[int] | None, kind: str, command: int, *, only_airborne: bool
    ) -> dict[int, str]:
        targets = list(self._bindings) if drones is None else drones
        if only_airborne and drones is None:
            targets = [d for d in targets if self.airborne(d)]

        def one(d: int) -> tuple[int, str]:
            try:
                return d, self._command(d, kind, command)
            except CommandRefused as exc:
                self.events.emit("alarm", f"{kind}_failed", str(exc), drone=d)
                return d, f"failed: {exc}"

        return dict(self._pool.map(one, targets))

    def replace(self, drone: int, sysid: int) -> None:
        """Step 7: bind airframe ``sysid`` to drone ``drone`` (a lost drone's ID) and launch."""
        if sysid in self._bindings.values() and self.drone_of(sysid) != drone:
            raise OcuError(f"airframe {sysid} already flies drone {self.drone_of(sysid)}")
        af = self.fleet.get(sysid)
        if af is None or af.lost:
            raise OcuError(f"airframe {sysid} is not heard from: it cannot replace drone {drone}")
        old = self._bindings.get(drone)
        with self._lock:
            self._bindings[drone] = sysid
            self._pending.pop(drone, None)
        self.db.bind(drone, sysid)
        self.events.emit(
            "warning",
            "replace",
            f"drone {drone}: airframe {sysid} replaces airframe {old}",
            drone=drone,
            sysid=sysid,
        )
        with self._lock:
            self._pending[drone] = Scheduled(drone, time.time())
        self.db.add_command(
            "launch_scheduled",
            drone=drone,
            sysid=sysid,
            status="pending",
            detail=f"{time.time():.3f}",
        )

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
