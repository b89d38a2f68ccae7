"""Flight modes, arming, takeoff, landing and RTL of one vehicle (ArduCopter rules).

Custom mode numbers are ArduCopter's. Modes that need a position (GUIDED, AUTO, LOITER, RTL,
POSHOLD, BRAKE) are refused before the GPS has a 3-D fix; arming is refused before the fix
(unless ARMING_CHECK is 0 or the arm is forced) and in modes that do not allow arming. A
vehicle landed by LAND, RTL or a mission's NAV_LAND disarms on touchdown; one left armed on
the ground disarms after DISARM_DELAY seconds.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._geo import latlon_from_ne, ne_from_latlon

if TYPE_CHECKING:
    from sitl._vehicle import Vehicle

log = logging.getLogger("sitl.flight")

FORCE_MAGIC = 21196
RESULT_ACCEPTED: int = mavlink.MAV_RESULT_ACCEPTED
RESULT_FAILED: int = mavlink.MAV_RESULT_FAILED
RESULT_DENIED: int = mavlink.MAV_RESULT_DENIED


class Mode(IntEnum):
    """ArduCopter custom modes this stub flies."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    POSHOLD = 16
    BRAKE = 17


NEEDS_POSITION = {Mode.AUTO, Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.POSHOLD, Mode.BRAKE}
ALLOWS_ARMING = {Mode.STABILIZE, Mode.ALT_HOLD, Mode.GUIDED, Mode.LOITER, Mode.POSHOLD}
USER_TAKEOFF = {Mode.GUIDED, Mode.LOITER, Mode.POSHOLD}
GUIDED_LIKE = {Mode.GUIDED}
GUID_WPNAV = 1 << 6  # GUID_OPTIONS: position targets fly waypoint legs

Callback = Callable[[], None]


class Flight:
    """Discrete flight state of vehicle ``v.i``; motion is delegated to the fleet arrays."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.mode = Mode.STABILIZE
        self.home: tuple[float, float, float] | None = None
        self.taking_off = False
        self._on_arrive: Callback | None = None
        self._on_touchdown: Callback | None = None
        self._on_timer: Callback | None = None
        self.rtl_stage = ""

    # ----------------------------------------------------------------------- geometry
    @property
    def i(self) -> int:
        return self.v.i

    def local_of(self, lat: float, lon: float, alt_amsl: float) -> tuple[float, float, float]:
        f = self.v.fleet
        n, e = ne_from_latlon(float(f.lat0[self.i]), float(f.lon0[self.i]), lat, lon)
        return float(n), float(e), alt_amsl - float(f.alt0[self.i])

    def position(self) -> tuple[float, float, float]:
        """True (noise-free) latitude, longitude and AMSL altitude."""
        return self._latlon(self.v.fleet.kin.pos[self.i])

    def estimated_position(self) -> tuple[float, float, float]:
        """What the autopilot believes (GPS error included): home, "here", telemetry."""
        return self._latlon(self.v.fleet.kin.estimate(self.i))

    def _latlon(self, p: npt.NDArray[np.float64]) -> tuple[float, float, float]:
        f = self.v.fleet
        n, e, u = (float(x) for x in p)
        lat, lon = latlon_from_ne(float(f.lat0[self.i]), float(f.lon0[self.i]), n, e)
        return float(lat), float(lon), float(f.alt0[self.i] + u)

    def home_alt(self) -> float:
        return self.home[2] if self.home else float(self.v.fleet.alt0[self.i])

    def relative_to_local_up(self, rel_alt: float) -> float:
        return self.home_alt() + rel_alt - float(self.v.fleet.alt0[self.i])

    @property
    def airborne(self) -> bool:
        return bool(self.v.fleet.kin.airborne[self.i])

    @property
    def armed(self) -> bool:
        return bool(self.v.fleet.armed[self.i])

    @property
    def has_fix(self) -> bool:
        return bool(self.v.fleet.has_fix[self.i])

    # ------------------------------------------------------------------------- motion
    def _motion(
        self,
        arrive: Callback | None = None,
        touchdown: Callback | None = None,
        timer: Callback | None = None,
    ) -> None:
        self._on_arrive, self._on_touchdown, self._on_timer = arrive, touchdown, timer
        self.v.fleet.timer_at[self.i] = math.inf

    def fly_to_local(
        self, n: float, e: float, u: float, *, radius: float = -1.0,
        arrive: Callback | None = None, vertical: bool = False,
    ) -> None:  # fmt: skip
        self._motion(arrive=arrive)
        self.taking_off = False
        self.v.fleet.kin.fly_to(self.i, n, e, max(u, 0.0), radius, vertical=vertical)

    def here(self) -> tuple[float, float, float]:
        """The estimated local position (north, east, up)."""
        n, e, u = (float(x) for x in self.v.fleet.kin.estimate(self.i))
        return n, e, u

    def hold(self) -> None:
        self._motion()
        self.taking_off = False
        if self.airborne:
            self.v.fleet.kin.hold(self.i)

    def start_timer(self, seconds: float, callback: Callback) -> None:
        self._on_timer = callback
        self.v.fleet.timer_at[self.i] = self.v.now + max(seconds, 0.0)

    def descend_and_land(
        self, done: Callback | None = None, over: tuple[float, float] | None = None
    ) -> None:
        self._motion(touchdown=done or self._landed_disarm)
        self.taking_off = False
        if self.airborne:
            self.v.fleet.kin.land(self.i, *(over or (None, None)))
        elif self.armed:
            self.disarm(force=True, reason="landed")

    def _landed_disarm(self) -> None:
        self.disarm(force=True, reason="landed")

    # -------------------------------------------------------------------- event entry
    def on_arrived(self) -> None:
        cb, self._on_arrive = self._on_arrive, None
        if cb is not None:
            cb()

    def on_touchdown(self) -> None:
        self.taking_off = False
        cb, self._on_touchdown = self._on_touchdown, None
        if cb is not None:
            cb()

    def on_timer(self) -> None:
        cb, self._on_timer = self._on_timer, None
        if cb is not None:
            cb()

    def on_crashed(self) -> None:
        self._motion()
        self.taking_off = False
        if self.armed:
            self.v.statustext(mavlink.MAV_SEVERITY_EMERGENCY, "Crash: Disarming")
            self.disarm(force=True, reason="crash")

    def on_battery_empty(self) -> None:
        self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Battery 1 is critical, no power")
        if self.armed and not self.airborne:
            self.disarm(force=True, reason="battery")

    def auto_disarm(self) -> None:
        self.disarm(force=True, reason="auto disarm")

    def on_gps_fix(self) -> None:
        if self.home is None:
            self.home = self.estimated_position()
            self.v.statustext(mavlink.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
            self.v.send_home()

    # -------------------------------------------------------------------------- modes
    def set_mode(self, number: int) -> bool:
        """Change mode as ArduCopter would; False (with a STATUSTEXT) when refused."""
        try:
            mode = Mode(number)
        except ValueError:
            self.v.statustext(mavlink.MAV_SEVERITY_WARNING, f"Mode change to {number} failed")
            return False
        if mode in NEEDS_POSITION and not self.has_fix:
            self.v.statustext(
                mavlink.MAV_SEVERITY_WARNING,
                f"Mode change to {mode.name} failed: requires position",
            )
            return False
        if mode == Mode.AUTO and not self.v.runner.can_start():
            return False
        self.mode = mode
        self.v.fleet.kin.speed_cmd[self.i] = 0.0
        if mode != Mode.AUTO:
            self.v.runner.stop()
        if mode == Mode.AUTO:
            if self.armed:
                self.v.runner.start()
            else:
                self.hold()
        elif mode == Mode.LAND:
            self.descend_and_land()
        elif mode == Mode.RTL:
            self.start_rtl()
        elif not (mode in GUIDED_LIKE and self.taking_off):
            self.hold()
        self.v.send_heartbeat()
        return True

    # ------------------------------------------------------------------------- arming
    def arm(self, *, force: bool = False) -> int:
        if self.armed:
            return RESULT_ACCEPTED
        checks = force or self.v.params["ARMING_CHECK"] == 0
        batt = self.v.fleet.batt
        if not force and batt.empty(self.i):
            self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, "PreArm: Battery below minimum")
            return RESULT_FAILED
        if not checks and not self.has_fix:
            self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, "PreArm: GPS 1: Bad fix")
            return RESULT_FAILED
        if not force and self.mode not in ALLOWS_ARMING:
            self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
            return RESULT_FAILED
        f = self.v.fleet
        f.armed[self.i] = True
        f.kin.motors[self.i] = not batt.empty(self.i)
        f.landed_since[self.i] = self.v.now
        if self.has_fix and not self.airborne:
            self.home = self.estimated_position()  # ArduCopter resets home on arming
            self.v.send_home()
        self.v.statustext(mavlink.MAV_SEVERITY_INFO, "Arming motors")
        self.v.send_heartbeat()
        return RESULT_ACCEPTED

    def disarm(self, *, force: bool = False, reason: str = "command") -> int:
        if not self.armed:
            return RESULT_ACCEPTED
        if self.airborne and not force:
            self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying")
            return RESULT_FAILED
        f = self.v.fleet
        f.armed[self.i] = False
        f.kin.motors[self.i] = False
        self.taking_off = False
        self._motion()
        self.v.runner.on_disarmed()
        log.debug("vehicle %d disarmed (%s)", self.v.sysid, reason)
        self.v.statustext(mavlink.MAV_SEVERITY_INFO, "Disarming motors")
        self.v.send_heartbeat()
        return RESULT_ACCEPTED

    # ------------------------------------------------------------------------ takeoff
    def takeoff(self, rel_alt: float, *, done: Callback | None = None, auto: bool = False) -> int:
        if not self.armed or self.airborne:
            return RESULT_FAILED
        if not auto and self.mode not in USER_TAKEOFF:
            return RESULT_FAILED
        if not math.isfinite(rel_alt) or rel_alt <= 0.0:
            return RESULT_FAILED
        if not self.v.fleet.kin.motors[self.i]:
            return RESULT_FAILED
        n, e, _ = self.here()
        self.v.fleet.kin.airborne[self.i] = True
        self.fly_to_local(
            n,
            e,
            self.relative_to_local_up(rel_alt),
            radius=0.3,
            arrive=done or self._takeoff_done,
            vertical=True,
        )  # fmt: skip  (NAV_TAKEOFF climbs straight up)
        self.taking_off = True
        return RESULT_ACCEPTED

    def _takeoff_done(self) -> None:
        self.taking_off = False

    # ------------------------------------------------------------------------- guided
    def guided_goto(self, lat: float, lon: float, alt_amsl: float) -> bool:
        """GUIDED position target (while flying): ArduCopter's position control, or with
        GUID_OPTIONS bit 6 (WPNavUsedForPosControl) a waypoint leg (S-curve)."""
        if self.mode not in GUIDED_LIKE or not self.armed or not self.airborne:
            return False
        n, e, u = self.local_of(lat, lon, alt_amsl)
        if int(self.v.params["GUID_OPTIONS"]) & GUID_WPNAV:
            self.fly_to_local(n, e, u)
        else:
            self._motion()
            self.taking_off = False
            self.v.fleet.kin.goto(self.i, n, e, max(u, 0.0))
        return True

    def guided_posvel(
        self,
        lat: float,
        lon: float,
        alt_amsl: float,
        vel_ned: tuple[float, float, float],
        acc_ned: tuple[float, float, float] | None = None,
    ) -> bool:
        """GUIDED position + velocity (+ acceleration) target (SET_POSITION_TARGET with them
        in the mask: ArduCopter's set_destination_posvelaccel)."""
        if self.mode not in GUIDED_LIKE or not self.armed or not self.airborne:
            return False
        n, e, u = self.local_of(lat, lon, alt_amsl)
        self._motion()
        self.taking_off = False
        vn, ve, vd = vel_ned
        acc = None if acc_ned is None else np.array([acc_ned[0], acc_ned[1], -acc_ned[2]])
        self.v.fleet.kin.fly_posvel(self.i, np.array([n, e, u]), np.array([vn, ve, -vd]), acc)
        return True

    def guided_velocity(self, vel_ned: tuple[float, float, float]) -> bool:
        """GUIDED velocity-only target: a posvel target starting at the current one."""
        if self.mode not in GUIDED_LIKE or not self.armed or not self.airborne:
            return False
        self._motion()
        self.taking_off = False
        vn, ve, vd = vel_ned
        self.v.fleet.kin.fly_velocity(self.i, np.array([vn, ve, -vd]))
        return True

    # ---------------------------------------------------------------------------- RTL
    def start_rtl(self, done: Callback | None = None) -> None:
        """Climb to RTL_ALT (if lower), fly home, land, disarm (ArduCopter RTL)."""
        if not self.airborne:
            self.descend_and_land(done)
            return
        k = self.v.fleet.kin
        p = self.here()
        home = self.home or self.estimated_position()
        hn, he, _ = self.local_of(home[0], home[1], home[2])
        rtl_up = self.relative_to_local_up(self.v.params["RTL_ALT"] / 100.0)
        cruise_up = max(p[2], rtl_up)
        speed = self.v.params["RTL_SPEED"] / 100.0
        land_done = done or self._landed_disarm

        def final() -> None:
            self.rtl_stage = "land"
            self.descend_and_land(land_done, over=(hn, he))

        def go_home() -> None:
            self.rtl_stage = "return"
            self.fly_to_local(hn, he, cruise_up, radius=1.0, arrive=final)
            if speed > 0:
                k.speed_cmd[self.i] = speed

        if cruise_up - p[2] > 0.5:
            self.rtl_stage = "climb"
            self.fly_to_local(p[0], p[1], cruise_up, radius=0.5, arrive=go_home, vertical=True)
        else:
            go_home()
