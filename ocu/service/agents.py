"""The OCU's side of the agent contract: identity parameters, the waypoint table, commands.

One table push at a time per airframe (two overlapping uploads flood an agent and could leave a
table no certificate has seen); the table is read after the lock is taken, so the last push
carries the last edit. Commands are checked against their COMMAND_ACK and recorded.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.errors import OcuError
from ocu.fleet.fleet import AGENT, Fleet
from ocu.link.command import CommandError, command_long, result_name, set_param
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, MissionPushError, push_and_verify
from ocu.planning.waypoint_table import waypoint_table
from ocu.service.events import EventLog
from ocu.service.planbook import PlanBook
from ocu.store import Database


class CommandRefused(OcuError):
    """A drone refused or did not answer a command (the reason says which and why)."""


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
        sysid_of: Callable[[int], int],
        bindings: Callable[[], dict[int, int]],
        pool: ThreadPoolExecutor,
    ) -> None:
        self.hub, self.fleet, self.planbook, self.db, self.events = hub, fleet, planbook, db, events
        self._sysid_of = sysid_of
        self._bindings = bindings
        self._pool = pool
        self._lock = threading.Lock()
        self._push_locks: dict[int, threading.Lock] = {}

    def _table_items(self) -> list[Item]:
        table = waypoint_table(self.planbook.mission.plan)
        return [Item(seq=t.seq, lat=t.lat, lon=t.lon, alt=t.alt) for t in table.items]

    def _push_lock(self, sysid: int) -> threading.Lock:
        with self._lock:
            return self._push_locks.setdefault(sysid, threading.Lock())

    def push_table(self, sysid: int) -> float:
        """Push the current table to one airframe, verified; one push at a time per airframe,
        and the table is read after the lock is taken, so the last push carries the last edit."""
        with self._push_lock(sysid):
            return push_and_verify(self.hub, sysid, AGENT, self._table_items())

    def prepare(self, drone: int) -> float:
        """Give the agent of ``drone`` its identity (parameters) and the table, verified."""
        plan = self.planbook.mission.plan
        cell, swarm_id = plan.cell_of(drone)
        sysid = self._sysid_of(drone)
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
            self.push_table(sysid)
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
        targets = [(d, s) for d, s in self._bindings().items() if self.fleet.get(s) is not None]

        def push(ds: tuple[int, int]) -> tuple[int, str]:
            d, s = ds
            try:
                return d, f"ok in {self.push_table(s) * 1e3:.0f} ms"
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
    def command(self, drone: int, kind: str, command: int) -> str:
        sysid = self._sysid_of(drone)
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
