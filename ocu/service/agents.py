"""The OCU's side of the agent contract: identity parameters, the waypoint table, commands.

One table push at a time per airframe (two overlapping uploads flood an agent and could leave a
table no certificate has seen); the table is read after the lock is taken, so the last push
carries the last edit. Commands are checked against their COMMAND_ACK and recorded.

Nothing is sent to an agent that is not heard. ArduPilot routes a message for a component it
has never heard to the autopilot itself, so to a drone without a live agent the OCU's land-now
would make the autopilot LAND, a table upload would replace the autopilot's own mission,
MISSION_START would put it in AUTO and return-now in RTL — while the OCU waited for an agent
that never answers. If the autopilot answers a command meant for the agent anyway (the agent
fell silent in between), the error says what the autopilot did. One exception, deliberate and
said so: land-now for an armed airframe whose agent is silent goes to the autopilot itself
(NAV_LAND where it is; a drone whose agent died hovers in GUIDED in everyone's way).
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import CancelledError, ThreadPoolExecutor
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import LAND_NOW
from ocu.bus import PlanChanged
from ocu.errors import AgentSilent, CommandError, CommandRefused, MissionPushError
from ocu.fleet.fleet import AGENT, AUTOPILOT, Fleet
from ocu.link.command import command_long, result_name, set_param
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, push_and_verify
from ocu.planning.waypoint_table import agent_parameters, table_of
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.planbook import PlanBook
from ocu.store import Database


class AgentLink:
    """Talks to the onboard agents (compid 191) of the bound airframes."""

    def __init__(
        self,
        *,
        hub: LinkHub,
        fleet: Fleet,
        planbook: PlanBook,
        db: Database,
        events: EventLog,
        bindings: Bindings,
        pool: ThreadPoolExecutor,
    ) -> None:
        self.hub, self.fleet, self.planbook, self.db, self.events = hub, fleet, planbook, db, events
        self._bindings = bindings
        self._pool = pool
        self._lock = threading.Lock()
        self._push_locks: dict[int, threading.Lock] = {}
        #: the service is stopping: a push still running (after an edit) ends quietly, its
        #: link and database closing under it
        self.closed = False

    def _table_items(self, drone: int) -> list[Item]:
        """The items of ``drone``'s table: its cell's (no drone holds the whole swarm's)."""
        table = table_of(self.planbook.mission.plan, drone)
        return [Item(seq=t.seq, lat=t.lat, lon=t.lon, alt=t.alt) for t in table.items]

    def _push_lock(self, sysid: int) -> threading.Lock:
        with self._lock:
            return self._push_locks.setdefault(sysid, threading.Lock())

    def require_agent(self, sysid: int, drone: int | None = None) -> None:
        """Raise :class:`AgentSilent` unless the agent of ``sysid`` was heard lately."""
        af = self.fleet.get(sysid)
        who = f"drone {drone} (airframe {sysid})" if drone is not None else f"airframe {sysid}"
        if af is None or af.lost:
            raise AgentSilent(f"{who} is not heard: nothing was sent")
        silent = time.time() - af.agent.last_seen
        if af.agent.last_seen <= 0.0 or silent > self.fleet.lost_after_s:
            since = (
                "has never been heard"
                if af.agent.last_seen <= 0.0
                else f"silent for {silent:.0f} s"
            )
            raise AgentSilent(
                f"{who}: its onboard agent (component {AGENT}) {since}, so nothing was sent "
                "(ArduPilot would carry out a message for a silent component itself); restart "
                "the agent on its companion computer — land-now still reaches an armed airframe "
                "through its autopilot"
            )

    def push_table(self, sysid: int, drone: int) -> float:
        """Push ``drone``'s current table to the airframe flying it, verified; one push at a
        time per airframe, and the table is read after the lock is taken, so the last push
        carries the last edit."""
        self.require_agent(sysid)
        with self._push_lock(sysid):
            return push_and_verify(self.hub, sysid, AGENT, self._table_items(drone))

    def prepare(self, drone: int, *, quiet: bool = False) -> float:
        """Give the agent of ``drone`` its identity (parameters) and the table, verified
        (``quiet``: an early try, retried at launch; a failure raises no alarm)."""
        sysid = self._bindings.sysid_of(drone)
        params = agent_parameters(self.planbook.mission.plan, drone)
        t0 = time.monotonic()
        try:
            self.require_agent(sysid, drone)
            for name, value in params.items():
                set_param(self.hub, sysid, AGENT, name, float(value))
            self.push_table(sysid, drone)
        except (CommandError, MissionPushError, CommandRefused) as exc:
            if quiet:
                raise
            self.events.emit(
                "alarm",
                "prepare_failed",
                str(exc)
                if isinstance(exc, AgentSilent)
                else f"drone {drone} (airframe {sysid}): {exc}",
                drone=drone,
                sysid=sysid,
            )
            raise
        return time.monotonic() - t0

    def on_plan(self, event: PlanChanged) -> None:
        """An accepted edit: the new table goes to every drone (adopted at a leg end), from a
        thread of its own (the edit's answer does not wait for the pushes). A new plan is
        pushed to each drone as it is prepared for launch."""
        if event.cause == "edit":
            threading.Thread(target=self.push_table_to_all, name="ocu push", daemon=True).start()

    def push_table_to_all(self) -> dict[int, str]:
        """Push the current table to every bound airframe heard from (after an edit)."""
        targets = [(d, s) for d, s in self._bindings.items() if self.fleet.get(s) is not None]

        def push(ds: tuple[int, int]) -> tuple[int, str]:
            d, s = ds
            try:
                return d, f"ok in {self.push_table(s, d) * 1e3:.0f} ms"
            except (MissionPushError, AgentSilent) as exc:
                if self.closed:
                    return d, "stopped: the OCU is stopping"
                self.events.emit("alarm", "push_failed", str(exc), drone=d, sysid=s)
                return d, f"failed: {exc.reason if isinstance(exc, MissionPushError) else exc}"

        try:
            results = dict(self._pool.map(push, targets))
        except (RuntimeError, CancelledError):  # the pool shut down under it
            if not self.closed:
                raise
            return {}
        if self.closed:
            return results
        ok = sum(1 for r in results.values() if r.startswith("ok"))
        self.events.emit(
            "info" if ok == len(results) else "warning",
            "table_pushed",
            f"waypoint table pushed to {ok}/{len(results)} drones",
            data={"results": {str(k): v for k, v in results.items()}},
        )
        return results

    # -- commands ----------------------------------------------------------------------------
    def command(self, drone: int, kind: str, command: int) -> str:
        sysid = self._bindings.sysid_of(drone)
        rec = self.db.add_command(kind, drone=drone, sysid=sysid)
        try:
            self.require_agent(sysid, drone)
        except AgentSilent as exc:
            af = self.fleet.get(sysid)
            if command == LAND_NOW and af is not None and af.armed and not af.lost:
                return self._land_by_autopilot(drone, sysid, rec.id)
            self.db.finish_command(rec.id, "failed", str(exc))
            raise
        autopilot = self.hub.waiter(sysid, AUTOPILOT, "COMMAND_ACK")
        try:
            result = command_long(self.hub, sysid, AGENT, command)
        except CommandError as exc:
            did = self._autopilot_did(autopilot, sysid, command)
            reason = f"{exc}; {did}" if did else str(exc)
            self.db.finish_command(rec.id, "failed", reason)
            raise CommandRefused(f"drone {drone} (airframe {sysid}): {reason}") from None
        finally:
            self.hub.drop(autopilot)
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

    def _land_by_autopilot(self, drone: int, sysid: int, row: int) -> str:
        """Land-now with the agent silent: NAV_LAND to the autopilot itself, said plainly."""
        who = f"drone {drone} (airframe {sysid})"
        try:
            result = command_long(self.hub, sysid, AUTOPILOT, mavlink.MAV_CMD_NAV_LAND)
        except CommandError as exc:
            self.db.finish_command(row, "failed", f"agent silent; autopilot: {exc}")
            raise CommandRefused(f"{who}: agent silent, and the autopilot: {exc}") from None
        name = result_name(result)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            self.db.finish_command(row, "failed", f"agent silent; autopilot answered {name}")
            raise CommandRefused(f"{who}: agent silent, and the autopilot answered {name}")
        self.db.finish_command(row, "accepted", f"{name} by the autopilot (agent silent)")
        self.events.emit(
            "alarm", "land_now",
            f"{who}: its agent is silent, so its autopilot was told to LAND where it is "
            "(the way down is on no certified path)",
            drone=drone, sysid=sysid,
        )  # fmt: skip
        return name

    def _autopilot_did(self, waiter: Any, sysid: int, command: int) -> str | None:
        """What the autopilot itself made of a command meant for the agent (ArduPilot's
        routing of an unknown component), from its COMMAND_ACK and its mode now."""
        ack = self.hub.next(waiter, 0.05, lambda m: m.command == command)
        if ack is None:
            return None
        af = self.fleet.get(sysid)
        mode = f", and it is now in {af.mode}" if af is not None else ""
        return (
            f"the autopilot answered it itself ({result_name(int(ack.result))}){mode}: "
            "the agent is not there to act on it"
        )
