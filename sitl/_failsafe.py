"""The vehicle's own failsafes, as ArduCopter 4.5.5 takes them (Copter's events.cpp,
AP_BattMonitor): a lost ground station and a low or critical battery.

- Ground station: once a HEARTBEAT from ``SYSID_MYGCS`` has been heard, more than
  ``FS_GCS_TIMEOUT`` seconds without one, armed, with ``FS_GCS_ENABLE`` set, says
  "GCS Failsafe" and acts: 1 RTL, 2 and 3 (SmartRTL here as RTL) RTL, 4 and 5 LAND, 6 RTL,
  7 BRAKE (LAND when a mode is refused). A heartbeat again says "GCS Failsafe Cleared".
- Battery: below ``BATT_LOW_VOLT`` (``BATT_CRT_VOLT``) for ``BATT_LOW_TIMER`` seconds, or with
  less than ``BATT_LOW_MAH`` (``BATT_CRT_MAH``) left, each set above 0, says "Battery 1 is low
  (critical) <V> used <mAh>" once per level and acts by ``BATT_FS_LOW_ACT``
  (``BATT_FS_CRT_ACT``): 0 nothing, 1 LAND, 2 RTL, 3 SmartRTL (here RTL), 4 SmartRTL (here
  LAND), 5 disarm at once, 6 RTL. A level is not cleared until the battery is replaced.

Either on the ground (not airborne) disarms instead, as ``should_disarm_on_failsafe`` does.
Checked at ``CHECK_HZ`` of simulated time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._flight import Mode

if TYPE_CHECKING:
    from sitl._vehicle import Vehicle

M = mavlink
CHECK_HZ = 2.0  #: ArduCopter checks at 10 Hz; against 5 s and 10 s timers this is as good
#: FS_GCS_ENABLE -> the mode it starts (SmartRTL is not simulated: RTL or LAND as its fallback)
GCS_ACTION = {1: Mode.RTL, 2: Mode.RTL, 3: Mode.RTL, 4: Mode.LAND, 5: Mode.LAND, 6: Mode.RTL,
              7: Mode.BRAKE}  # fmt: skip
#: BATT_FS_*_ACT -> the mode it starts (5, terminate, disarms)
BATTERY_ACTION = {1: Mode.LAND, 2: Mode.RTL, 3: Mode.RTL, 4: Mode.LAND, 6: Mode.RTL}
TERMINATE = 5


class Failsafes:
    """The ground-station and battery failsafes of one vehicle."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.gcs_seen: float | None = None  #: the last HEARTBEAT from SYSID_MYGCS
        self.gcs = False  #: the ground-station failsafe is on
        self.battery = 0  #: 0 none, 1 low, 2 critical
        self._below: dict[int, float] = {}  #: level -> since when the voltage is below it

    def heard(self, sysid: int, now: float) -> None:
        """A HEARTBEAT from ``sysid``."""
        if sysid != int(self.v.params["SYSID_MYGCS"]):
            return
        self.gcs_seen = now
        if self.gcs:
            self.gcs = False
            self.v.statustext(M.MAV_SEVERITY_CRITICAL, "GCS Failsafe Cleared")

    def reset_battery(self) -> None:
        """A fresh battery (a recharge or a swap)."""
        self.battery, self._below = 0, {}

    def check(self, now: float) -> None:
        """(armed vehicles, at CHECK_HZ)"""
        self._check_gcs(now)
        self._check_battery(now)

    def _check_gcs(self, now: float) -> None:
        p = self.v.params
        action = int(p["FS_GCS_ENABLE"])
        if self.gcs or action == 0 or self.gcs_seen is None:
            return
        if now - self.gcs_seen <= p["FS_GCS_TIMEOUT"]:
            return
        self.gcs = True
        self.v.statustext(M.MAV_SEVERITY_WARNING, "GCS Failsafe")
        self._act(GCS_ACTION.get(action, Mode.RTL))

    def _check_battery(self, now: float) -> None:
        p, b, i = self.v.params, self.v.fleet.batt, self.v.i
        volts = b.voltage_of(i)
        left = float(p["BATT_CAPACITY"]) - float(b.consumed_mah[i])  # as ArduPilot: the param
        for level, (volt_p, mah_p, act_p, word) in (
            (2, ("BATT_CRT_VOLT", "BATT_CRT_MAH", "BATT_FS_CRT_ACT", "critical")),
            (1, ("BATT_LOW_VOLT", "BATT_LOW_MAH", "BATT_FS_LOW_ACT", "low")),
        ):
            if self.battery >= level:
                return
            threshold = p[volt_p]
            if threshold > 0 and volts < threshold:
                since = self._below.setdefault(level, now)
            else:
                self._below.pop(level, None)
                since = None
            timed = since is not None and now - since >= p["BATT_LOW_TIMER"]
            if not timed and not (p[mah_p] > 0 and left < p[mah_p]):
                continue
            self.battery = level
            used = float(b.consumed_mah[i])
            self.v.statustext(M.MAV_SEVERITY_WARNING,
                              f"Battery 1 is {word} {volts:.2f}V used {used:.0f} mAh")  # fmt: skip
            action = int(p[act_p])
            if action == TERMINATE:
                self.v.flight.disarm(force=True, reason="battery failsafe")
            elif action in BATTERY_ACTION:
                self._act(BATTERY_ACTION[action])
            return

    def _act(self, mode: Mode) -> None:
        fl = self.v.flight
        if not fl.airborne:
            fl.disarm(force=True, reason="failsafe")
            return
        if fl.mode == mode:
            return
        if not fl.set_mode(int(mode)):
            fl.set_mode(int(Mode.LAND))
