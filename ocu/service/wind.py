"""The wind limit in the air: every autopilot's own wind estimate against the mission's limit.

The corridor was measured up to the mission's ``wind_limit_mps`` (:mod:`ocu.safety.envelope`);
above it, the clearance the operator sees is no longer backed by a measurement. ArduPilot
estimates the wind it flies in and reports it in the WIND message (id 168: the direction it
blows *from*, speed); the stand-in sends it too. The OCU asks every airframe for it once a
second (SET_MESSAGE_INTERVAL, again when it goes stale: :mod:`ocu.service.telemetry`) and,
when any airframe's estimate is over the limit, raises one alarm and acts by the mission's
``wind_action``. ArduCopter 4.5 estimates wind only in flight and only with EKF3 drag fusion
configured (EK3_DRAG_BCOEF_X/_Y or EK3_DRAG_MCOEF); otherwise WIND says 0 m/s from -180°,
shown as ``estimating: false``:

- ``alarm``: the alarm only;
- ``hold`` (default): also no launch, scheduled, relaunch or by hand, until the wind drops;
- ``return``: also every flying drone is sent home (return-now) once, when the alarm rises.

The alarm clears when every estimate has been at or below ``CLEAR_FRACTION`` of the limit for
``CLEAR_S`` mission seconds (on the vehicles' mission clock, :class:`ocu.fleet.clock.MissionClock`:
a stand-in asked for x10 that flies x5 clears after 10 of its seconds, not 5), so a wind
hovering at the limit does not raise and clear it every second.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import PlanChanged
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.events import EventLog
from ocu.service.telemetry import STALE_S, TelemetryRates

M = mavlink
WIND_INTERVAL_S = 1.0
CLEAR_FRACTION = 0.9
CLEAR_S = 10.0


@dataclass
class _Held:
    sysid: int
    speed_mps: float
    from_deg: float


class WindWatch:
    """Asks for and judges the autopilots' wind estimates (called from the service's watch)."""

    def __init__(
        self, *, hub: LinkHub, fleet: Fleet, events: EventLog, limit_mps: float, action: str,
        drone_of: Callable[[int], int | None], return_all: Callable[[], object],
        clock: Callable[[], float] = time.time,
    ) -> None:  # fmt: skip
        self.hub, self.fleet, self.events = hub, fleet, events
        self.limit_mps = limit_mps
        self.action = action
        self._drone_of = drone_of
        self._return_all = return_all
        self._clock = clock
        self._rates = TelemetryRates(
            hub=hub, fleet=fleet, streams={M.MAVLINK_MSG_ID_WIND: WIND_INTERVAL_S}, clock=clock
        )
        self._lock = threading.Lock()
        self.alarm: _Held | None = None  #: the airframe whose estimate raised the alarm
        self._calm_since: float | None = None  #: mission seconds

    def configure(self, *, limit_mps: float, action: str) -> None:
        """A new plan: its mission's limit and action."""
        with self._lock:
            self.limit_mps, self.action = limit_mps, action

    def on_plan(self, event: PlanChanged) -> None:
        if event.cause == "new":
            cfg = event.mission.plan.config
            self.configure(limit_mps=cfg.wind_limit_mps, action=cfg.wind_action)

    def held(self) -> str | None:
        """Why launches are held now (None: they are not)."""
        with self._lock:
            al = self.alarm
            if al is None or self.action == "alarm":
                return None
            return (
                f"launches held: airframe {al.sysid} estimates {al.speed_mps:.1f} m/s of wind, "
                f"above the mission's limit of {self.limit_mps:g} m/s (wind_limit_mps)"
            )

    def tick(self) -> None:
        self._rates.tick()
        self._judge(self._clock())

    def _estimates(self, now: float) -> list[_Held]:
        out = []
        for af in list(self.fleet.airframes.values()):
            if af.lost or af.wind_mps is None or af.wind_time is None:
                continue
            if now - af.wind_time <= 5 * STALE_S:
                out.append(_Held(af.sysid, af.wind_mps, af.wind_from_deg or 0.0))
        return out

    def _judge(self, now: float) -> None:
        estimates = self._estimates(now)
        worst = max(estimates, key=lambda h: h.speed_mps, default=None)
        raised = cleared = False
        with self._lock:
            limit = self.limit_mps
            if self.alarm is None:
                if worst is not None and worst.speed_mps > limit:
                    self.alarm, self._calm_since, raised = worst, None, True
            elif worst is None or worst.speed_mps <= CLEAR_FRACTION * limit:
                here = self.fleet.mission_clock.at(now)
                self._calm_since = self._calm_since if self._calm_since is not None else here
                if here - self._calm_since >= CLEAR_S:
                    self.alarm, cleared = None, True
            else:
                self._calm_since = None
                if worst.speed_mps > self.alarm.speed_mps:
                    self.alarm = worst
            action = self.action
        if raised and worst is not None:
            self._raise(worst, limit, action)
        elif cleared:
            self.events.emit(
                "info", "wind",
                f"wind back under the mission's {limit:g} m/s limit on every airframe for "
                f"{CLEAR_S:g} s (cleared)" + (": launches resume" if action != "alarm" else ""),
                data={"raised": False, "limit_mps": limit},
            )  # fmt: skip

    def _raise(self, worst: _Held, limit: float, action: str) -> None:
        drone = self._drone_of(worst.sysid)
        who = f"airframe {worst.sysid}" + (f" (drone {drone})" if drone is not None else "")
        does = {
            "alarm": "the corridor was not measured for it",
            "hold": "launches held until it drops",
            "return": "every flying drone sent home, launches held",
        }[action]
        self.events.emit(
            "alarm", "wind",
            f"{who} estimates {worst.speed_mps:.1f} m/s of wind from {worst.from_deg:.0f}°, "
            f"above the mission's {limit:g} m/s limit: {does}",
            drone=drone, sysid=worst.sysid,
            data={"raised": True, "wind_mps": worst.speed_mps, "from_deg": worst.from_deg,
                  "limit_mps": limit, "action": action},
        )  # fmt: skip
        if action == "return":
            self._return_all()

    def _row(self, h: _Held) -> dict[str, Any]:
        drone = self._drone_of(h.sysid)
        return {
            "sysid": h.sysid, "drone": drone, "wind_mps": h.speed_mps, "from_deg": h.from_deg,
            "estimating": h.speed_mps > 0.0,  # exactly 0 (from -180): no estimate is made
        }  # fmt: skip

    def json(self) -> dict[str, Any]:
        now = self._clock()
        with self._lock:
            al = self.alarm
            limit, action = self.limit_mps, self.action
        return {
            "limit_mps": limit,
            "action": action,
            "alarm": None if al is None else self._row(al),
            "airframes": [self._row(h) for h in self._estimates(now)],
        }
