"""The service's live safety watch: feeds the :class:`~ocu.safety.monitor.Monitor` from the
fleet's positions (:class:`~ocu.bus.PositionHeard`), forgets lost airframes
(:class:`~ocu.bus.AirframeLost`), follows the plan (:class:`~ocu.bus.PlanChanged`), turns the
monitor's alarm transitions into events, and reports its figures.

The monitor is keyed by MAVLink system id (what the fleet hears); reports and events also name
the drone (global swarm index) each airframe is bound to.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import AirframeLost, LaunchFrom, PlanChanged, PositionHeard
from ocu.fleet.airframe import Airframe
from ocu.planning.plan import Plan
from ocu.safety.monitor import Alarm, Monitor
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog

_IN_AIR = {
    mavlink.MAV_LANDED_STATE_IN_AIR,
    mavlink.MAV_LANDED_STATE_TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING,
}
_MIN_ALT_M = 0.5  #: without EXTENDED_SYS_STATE: airborne if armed and above this

log = logging.getLogger("ocu.service.safety")


def usable(af: Airframe) -> bool:
    """A real fix: lat/lon on the globe, and not the all-zero position sent before one."""
    lat, lon = af.lat, af.lon
    if lat is None or lon is None or af.alt_rel_m is None:
        return False
    return -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and (lat, lon) != (0.0, 0.0)


def in_air(af: Airframe) -> bool:
    """Armed, not lost, and in the air (EXTENDED_SYS_STATE, else relative altitude)."""
    if not af.armed or af.lost:
        return False
    if af.landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED:
        return af.landed_state in _IN_AIR
    return af.alt_rel_m is not None and af.alt_rel_m > _MIN_ALT_M


class SafetyWatch:
    """One monitor per plan version, fed from the fleet (any link thread)."""

    def __init__(
        self, plan: Plan, events: EventLog, bindings: Bindings, *, time_scale: float = 1.0
    ) -> None:
        """``time_scale``: mission seconds per wall second (the fleet's clock is the wall's),
        what a drone's age is multiplied by to say how far it could have flown since."""
        self._events = events
        self._bindings = bindings
        self._lock = threading.Lock()
        self.monitor = Monitor(plan, time_scale=time_scale)

    def on_plan(self, event: PlanChanged) -> None:
        with self._lock:
            self.monitor.replan(event.mission.plan)

    def on_launch(self, event: LaunchFrom) -> None:
        with self._lock:
            self.monitor.launched_from(event.sysid, event.start)

    def on_lost(self, event: AirframeLost) -> None:
        self.gone(event.airframe.sysid, event.at)

    def on_position(self, event: PositionHeard) -> None:
        """Small work per message, events only on change. A position that is no fix is
        skipped; nothing here may break telemetry ingest."""
        try:
            self._on_position(event.airframe, event.at)
        except Exception:
            log.exception("safety monitor update of airframe %s", event.airframe.sysid)

    def _on_position(self, af: Airframe, now: float) -> None:
        if not in_air(af):
            if self.monitor.position(af.sysid) is not None:
                self.gone(af.sysid, now, "it landed" if not af.lost else "it was lost")
            return
        if usable(af):
            a = af.agent
            assert af.lat is not None and af.lon is not None and af.alt_rel_m is not None
            with self._lock:
                alarms = self.monitor.update(
                    af.sysid, af.lat, af.lon, af.alt_rel_m,
                    leg_from=a.leg_from, leg_to=a.leg_to, leg_rule=a.leg_rule,
                    table_crc=a.table_crc, cell=self._cell_of(af.sysid), now=now,
                    velocity=af.velocity_mps,
                )  # fmt: skip
            self._emit(alarms)

    def _cell_of(self, sysid: int) -> int:
        """The cell whose table the airframe's agent flies (0 for a spare: it flies none)."""
        plan = self.monitor.plan
        if len(plan.cells) == 1:
            return 0  # (every position asks: one cell, no lookup)
        drone = self._bindings.drone_of(sysid)
        if drone is None or not 0 <= drone < plan.drones:
            return 0
        return plan.cell_of(drone)[0].index

    def gone(self, sysid: int, now: float, why: str = "it was lost") -> list[Alarm]:
        """An airframe landed or was lost: forget it; its alarms end (and are logged)."""
        with self._lock:
            alarms = self.monitor.remove(sysid, now=now, why=why)
        self._emit(alarms)
        return alarms

    def _emit(self, alarms: list[Alarm]) -> None:
        if not alarms:
            return
        drone_of, who = self._bindings.drone_of, self._bindings.who

        for al in alarms:
            data: dict[str, Any] = {
                "raised": al.raised,
                "value_m": al.value_m,
                "limit_m": al.limit_m,
                "at": al.at,
            }
            if al.pair is not None:
                a, b = al.pair
                data |= {
                    "sysids": [a, b], "drones": [drone_of(a), drone_of(b)],
                    "measured_m": al.measured_m, "stale_s": al.stale_s,
                }  # fmt: skip
                what = f"{who(a)} and {who(b)} {al.value_m:.2f} m apart"
                if al.measured_m is not None and al.measured_m - al.value_m >= 0.005:
                    # widened: the older position may be that far behind its drone
                    age = al.stale_s or 0.0
                    what += f" ({al.measured_m:.2f} m measured, positions {age:.1f} s old)"
                drone, sysid = drone_of(a), a
            else:
                assert al.key is not None
                data |= {"sysid": al.key, "drone": drone_of(al.key)}
                what = f"{who(al.key)} {al.value_m:.2f} m off its leg"
                drone, sysid = drone_of(al.key), al.key
            limit = "separation" if al.kind == "separation" else "corridor"
            if al.raised:
                where = "below" if al.kind == "separation" else "outside"
                text = f"{what}: {where} the {al.limit_m:g} m {limit}"
            elif al.ended is not None:
                data["ended"] = al.ended
                text = f"{what} when last measured: {limit} alarm ended, {al.ended}"
            else:
                text = f"{what}: back within the {al.limit_m:g} m {limit} (cleared)"
            self._events.emit(
                "alarm" if al.raised else "info", al.kind, text,
                drone=drone, sysid=sysid, data=data,
            )  # fmt: skip

    def json(self) -> dict[str, Any]:
        """Current figures, naming drones beside system ids."""
        with self._lock:
            s = self.monitor.summary()
            legs = dict(self.monitor.legs())
        d = self._bindings.drone_of

        def pair(p: list[int]) -> dict[str, Any]:
            return {"sysids": p, "drones": [d(p[0]), d(p[1])]}

        for key in ("current_min", "all_time_min"):
            if s[key] is not None:
                s[key] |= pair(s[key].pop("pair"))
        s["closest_pairs"] = [p | pair(p.pop("pair")) for p in s["closest_pairs"]]
        s["cross_track"] = [
            {"sysid": int(k), "drone": d(int(k)), "cross_track_m": v, "leg": list(legs[int(k)])}
            for k, v in s.pop("cross_track_m").items()
        ]
        for al in s["alarms"]:
            if "pair" in al:
                al |= pair(al.pop("pair"))
            else:
                key = al.pop("key")
                al |= {"sysid": key, "drone": d(key)}
        return s
