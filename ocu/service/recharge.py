"""The recharge policy (Algorithm 1, step 8): with persistent flying on, a drone that landed on
its pad is recharged at the maintenance site and relaunched at its phase.

Only from its certified pad: a drone that landed anywhere else (land-now, a failsafe, a pilot,
a forged command) is held, said once, until the operator carries it to its pad and launches it.
Nothing is relaunched while STOP or a launch hold is in force, nor a drone the operator holds.
Time comes from the launch queue's clock.
"""

from __future__ import annotations

import logging
from concurrent.futures import Executor

from firmware_rules import AgentState
from ocu.bus import PlanChanged
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.launch_queue import LaunchQueue
from ocu.service.launch_site import LaunchSite
from ocu.service.maintenance import Recharger
from ocu.service.planbook import PlanBook
from ocu.store import Database

log = logging.getLogger("ocu.recharge")

RECHARGE_RETRY_S = 30.0  #: ask the maintenance site again if the battery has not filled
CHARGED_PCT = 95  #: battery at or above this: charged, relaunched at its phase


class RechargePolicy:
    def __init__(
        self, *, queue: LaunchQueue, bindings: Bindings, planbook: PlanBook, db: Database,
        events: EventLog, site: LaunchSite, recharger: Recharger, pool: Executor,
        persistent: bool,
    ) -> None:  # fmt: skip
        self.persistent = persistent  #: off: landed drones stay landed
        self.queue, self.bindings, self.planbook, self.db = queue, bindings, planbook, db
        self.events, self.site, self.recharger, self._pool = events, site, recharger, pool
        self.asked: dict[int, float] = {}  #: drone -> when its recharge was last asked for
        self._off_pad_said: set[int] = set()  #: drones held off their pads, alarm raised

    def on_plan(self, event: PlanChanged) -> None:
        if event.cause == "new":
            self.asked.clear()
            self._off_pad_said.clear()

    def tick(self) -> None:
        q = self.queue
        if not self.persistent or q.stopping or q.launch_hold() is not None:
            return
        now = q.clock()
        for d, sysid in self.bindings.items():
            af = q.drones.airframe(d)
            if af is None or af.lost or af.agent.state is not AgentState.LANDED:
                continue
            if q.queued(d) or d in q.held or not self._on_its_pad(d, sysid):
                continue
            asked = self.asked.get(d)
            if asked is None or now - asked > RECHARGE_RETRY_S / q.time_scale:
                self.asked[d] = now
                self._pool.submit(self._recharge, d, sysid)
                continue
            if (af.battery_pct or 0) >= CHARGED_PCT:
                self.asked.pop(d, None)
                due = self.next_phase(d, now)
                if q.schedule(d, due, "relaunch after recharge") is not None:
                    text = f"drone {d} relaunches in {due - now:.0f} s, at its phase"
                    self.events.emit("info", "relaunch", text, drone=d, sysid=sysid)

    def _on_its_pad(self, drone: int, sysid: int) -> bool:
        away = self.site.away_from_pad_m(drone, sysid)
        if away is None:
            return False  # not known yet: asked again next tick
        if away == 0.0:
            self._off_pad_said.discard(drone)
            return True
        self.queue.hold([drone])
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
        who = f"drone {drone} (airframe {sysid})"
        try:
            done = self.recharger.recharge(sysid)
        except Exception as exc:
            log.exception("recharge of airframe %d", sysid)
            self.events.emit(
                "warning", "recharge", f"{who}: recharge failed: {exc}", drone=drone, sysid=sysid
            )
            return
        if done:
            self.events.emit(
                "info", "recharge", f"{who} recharged at the maintenance site",
                drone=drone, sysid=sysid,
            )  # fmt: skip

    def next_phase(self, drone: int, now: float) -> float:
        """The next launch instant that puts the drone back at its scheduled phase."""
        mission = self.planbook.mission
        slot = next(s for s in mission.schedule.slots if s.drone == drone)
        period = float(mission.schedule.round_s[drone])
        epoch = float(self.db.get_meta("epoch") or now)
        scale = self.queue.time_scale
        k = max(0.0, (now - epoch - slot.launch_s / scale) / (period / scale))
        return epoch + (slot.launch_s + period * float(int(k) + 1)) / scale
