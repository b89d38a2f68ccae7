"""Flight modes, arming, takeoff, landing and RTL of one vehicle (ArduCopter rules).

Custom mode numbers are ArduCopter's, and so are the start-up rules (ArduCopter 4.5.5): the
EKF sets its origin and home some seconds after the GPS fix and uses GPS later still
(:class:`~sitl._config.VehicleConfig` ``ekf_origin_delay``, ``ekf_delay``). Disarmed, every
mode change is accepted (the arming checks guard the rest); armed, modes that need a position
(GUIDED, AUTO, LOITER, RTL, POSHOLD, BRAKE) are refused until the EKF uses GPS. Arming is
refused before the EKF has its origin ("Arm: AHRS: waiting for home"), in a position mode
before it uses GPS ("Arm: Need Position Estimate") and in modes that do not allow arming
(unless forced); while disarmed the failing check is reported every 30 s ("PreArm: ...").
A vehicle landed by LAND, RTL or a mission's NAV_LAND disarms on touchdown; one left armed on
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
AUTO_ALLOW_ARMING = 1 << 0  # AUTO_OPTIONS
USER_TAKEOFF = {Mode.GUIDED, Mode.LOITER, Mode.POSHOLD}
GUIDED_LIKE = {Mode.GUIDED}
GUID_WPNAV = 1 << 6  # GUID_OPTIONS: position targets fly waypoint legs
SPOOL_UP_S = 1.0  # ArduCopter leaves the ground about 1 s after NAV_TAKEOFF (motor spool-up)
SINK_TARGET_M = 10_000.0  # below ground: where a terrain target without terrain data leads

Callback = Callable[[], None]


class Flight:
    """Discrete flight state of vehicle ``v.i``; motion is delegated to the fleet arrays."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.mode = Mode.STABILIZE
        self.home: tuple[float, float, float] | None = None
        self.origin: tuple[float, float, float] | None = None  # the EKF origin (GPS_GLOBAL_ORIGIN)
        self.reports_target = False  # flying to a position: POSITION_TARGET_GLOBAL_INT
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

    @property
    def ekf_origin(self) -> bool:
        """The EKF has its origin: a position estimate (home can be set), not yet GPS-fused."""
        return bool(self.v.fleet.ekf_origin[self.i])

    @property
    def position_ok(self) -> bool:
        """The EKF uses GPS (ArduCopter's ``position_ok``)."""
        return bool(self.v.fleet.ekf_ready[self.i])

    # ------------------------------------------------------------------------- motion
    def _motion(
        self,
        arrive: Callback | None = None,
        touchdown: Callback | None = None,
        timer: Callback | None = None,
    ) -> None:
        self._on_arrive, self._on_touchdown, self._on_timer = arrive, touchdown, timer
        self.v.fleet.timer_at[self.i] = math.inf
        self.reports_target = False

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
        self.v.statustext(mavlink.MAV_SEVERITY_INFO, "GPS 1: detected as u-blox at 230400 baud")

    def on_ekf_origin(self) -> None:
        """NavEKF3 sets its origin where the vehicle is; home is set there too."""
        self.origin = self.estimated_position()
        self.v.send_built(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        if self.home is None:
            self.home = self.origin
            self.v.send_home()
        info = mavlink.MAV_SEVERITY_INFO
        self.v.statustext(info, "EKF3 IMU0 origin set")
        self.v.statustext(info, f"Field Elevation Set: {self.origin[2]:.0f}m")
        self.v.statustext(info, "EKF3 IMU1 origin set")  # SITL runs two EKF3 cores

    def on_ekf_ready(self) -> None:
        self.v.statustext(mavlink.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
        self.v.statustext(mavlink.MAV_SEVERITY_INFO, "EKF3 IMU1 is using GPS")

    def on_prearm_report(self) -> None:
        """Every 30 s while disarmed, ArduPilot reports the first failing pre-arm check."""
        reason = self.prearm_failure()
        if reason is not None:
            self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"PreArm: {reason}")

    # -------------------------------------------------------------------------- modes
    def set_mode(self, number: int) -> bool:
        """Change mode as ArduCopter would; False (with a STATUSTEXT) when refused. Disarmed,
        any mode is accepted (ArduCopter leaves the checks to arming)."""
        try:
            mode = Mode(number)
        except ValueError:
            self.v.statustext(mavlink.MAV_SEVERITY_WARNING, f"No such mode {number}")
            return False
        if self.armed and mode in NEEDS_POSITION and not self.position_ok:
            self.v.statustext(
                mavlink.MAV_SEVERITY_WARNING,
                f"Mode change to {mode.name} failed: requires position",
            )
            return False
        if self.armed and mode == Mode.AUTO and not self.v.runner.can_start():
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
    def prearm_failure(self, mode: Mode | None = None) -> str | None:
        """The first pre-arm check that fails for arming in ``mode`` (default: the current
        one), as ArduCopter words it; None if all pass."""
        mode = self.mode if mode is None else mode
        if self.v.fleet.batt.empty(self.i):
            return "Battery below minimum"
        if not self.ekf_origin and self.v.params["ARMING_CHECK"] != 0:
            return "AHRS: waiting for home"
        if mode in NEEDS_POSITION and not self.position_ok:
            return "Need Position Estimate"  # a mandatory check, even with ARMING_CHECK 0
        return self.v.fence.prearm_failure()

    def _mode_refuses_arming(self) -> str | None:
        mode = self.mode
        if mode == Mode.AUTO:
            if len(self.v.runner.items) <= 1:
                return "Mode requires mission"
            if int(self.v.params["AUTO_OPTIONS"]) & AUTO_ALLOW_ARMING:
                return None
        if mode not in ALLOWS_ARMING:
            return f"{mode.name} mode not armable"
        return None

    def arm(self, *, force: bool = False) -> int:
        if self.armed:
            return RESULT_ACCEPTED
        if not force:
            reason = self.prearm_failure() or self._mode_refuses_arming()
            if reason is not None:
                self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"Arm: {reason}")
                return RESULT_FAILED
        f = self.v.fleet
        batt = f.batt
        f.armed[self.i] = True
        f.kin.motors[self.i] = not batt.empty(self.i)
        f.landed_since[self.i] = self.v.now
        if self.ekf_origin and not self.airborne:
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
        target_up = self.relative_to_local_up(rel_alt)
        arrive = done or self._takeoff_done

        def lift() -> None:
            n, e, _ = self.here()
            self.v.fleet.kin.airborne[self.i] = True
            self.fly_to_local(n, e, target_up, radius=0.3, arrive=arrive, vertical=True)
            self.taking_off = True  # NAV_TAKEOFF climbs straight up

        self._motion()
        self.v.fleet.landed_since[self.i] = self.v.now
        self.taking_off = True
        self.start_timer(SPOOL_UP_S, lift)  # still on the ground (ON_GROUND) meanwhile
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
        if not self.v.fence.allows(n, e):
            return False  # ArduCopter: "destination outside fence", the target is dropped
        if int(self.v.params["GUID_OPTIONS"]) & GUID_WPNAV:
            self.fly_to_local(n, e, u)
        else:
            self._motion()
            self.taking_off = False
            self.v.fleet.kin.goto(self.i, n, e, max(u, 0.0))
        self.reports_target = True
        return True

    def guided_terrain_target(self) -> bool:
        """A GUIDED position target above terrain, without terrain data (ArduCopter 4.5.5
        SITL has none): the vehicle stops horizontally and sinks at WPNAV_SPEED_DN until it
        lands (then DISARM_DELAY disarms it), reporting no target."""
        if self.mode not in GUIDED_LIKE or not self.armed or not self.airborne:
            return False
        self._motion()
        self.taking_off = False
        k = self.v.fleet.kin
        n, e, _ = (float(x) for x in k.stopping_point(self.i))
        k.goto(self.i, n, e, -SINK_TARGET_M)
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
