"""What each vehicle's position controller tracks: a reference position, velocity and accel.

Four kinds of reference, one per vehicle (ArduCopter 4.5 semantics):

- ``POS`` (a position-only GUIDED target, GUID_OPTIONS bit 6 clear): ArduCopter's GUIDED
  position control, ``input_pos_xyz``: the controller's target starts at the vehicle's
  stopping point (when GUIDED position control starts) and is steered towards the target by
  AC_PosControl's jerk-limited input shaping (PSC_JERK_XY / _Z, WPNAV_ACCEL / _ACCEL_Z), its
  speed limited by WPNAV_SPEED / _UP / _DN for the direction from it to the target;
  horizontal and vertical are shaped separately, so a climbing or descending leg bows.
- ``PATH`` (an AUTO waypoint, a GUIDED target with GUID_OPTIONS bit 6, takeoff, RTL, hold):
  a straight leg
  from ``origin`` (the vehicle's stopping point when the leg was given) to ``dest``, with an
  S-curve speed profile (:mod:`sitl._scurve`) limited by WPNAV_SPEED / _UP / _DN (whichever
  binds for the slope), WPNAV_ACCEL / _ACCEL_Z and WPNAV_JERK. As in AC_WPNav, the profile's
  time runs slower while the vehicle lags behind it (the "track scaler").
- ``POSVEL`` (SET_POSITION_TARGET with position and velocity): the input position advances
  by the input velocity every step until the next message; after GUID_TIMEOUT without one the
  velocity is zeroed and the last position held. The controller's target follows the input
  through AC_PosControl's jerk-limited input shaping (PSC_JERK_XY / _Z).
- ``LAND``: hold the landing point horizontally; descend at WPNAV_SPEED_DN (or LAND_SPEED_HIGH)
  and, below 10 m, at LAND_SPEED (AC Mode::land_run_vertical_control).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from sitl._poscontrol import POSXY_P, POSZ_P, Limits, norm2, sqrt_controller
from sitl._scurve import Profiles

FloatArr = npt.NDArray[np.float64]
BoolArr = npt.NDArray[np.bool_]

PATH, POSVEL, LAND, POS = 0, 1, 2, 3
PSC_JERK_XY = 5.0  # m/s³, AC_PosControl input shaping
PSC_JERK_Z = 5.0
TIME_CONSTANT_RATIO = 4.0  # AP_Math CONTROL_TIME_CONSTANT_RATIO
LAND_ALT_LOW = 10.0  # m: below this LAND descends at LAND_SPEED
_EPS = 1e-9


def kinematic_limit(unit: FloatArr, max_xy: FloatArr, up: FloatArr, dn: FloatArr) -> FloatArr:
    """Largest speed (or acceleration) along ``unit`` within the horizontal/vertical limits."""
    xy = norm2(unit)
    z = unit[:, 2]
    max_z = np.where(z >= 0, up, dn)
    with np.errstate(divide="ignore"):
        lim = np.minimum(max_xy / xy, max_z / np.abs(z))
    return np.where(np.isfinite(lim), lim, 0.0)


class Reference:
    """Per-vehicle reference kind and state; :meth:`update` advances it one control step."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.kind = np.zeros(n, dtype=np.int8)
        self.pos = np.zeros((n, 3))  # what the controller tracks ...
        self.vel = np.zeros((n, 3))  # ... with velocity and acceleration feed-forward
        self.acc = np.zeros((n, 3))
        # PATH
        self.origin = np.zeros((n, 3))
        self.dest = np.zeros((n, 3))
        self.unit = np.zeros((n, 3))
        self.prof = Profiles(n)
        self.tau = np.zeros(n)  # profile time
        self.s0 = np.zeros(n)  # distance already flown when the profile was (re)planned
        self.s = np.zeros(n)  # distance along the leg
        self.speed = np.zeros(n)  # profile speed along the leg
        self.vplan = np.zeros(n)  # the speed limit the profile was planned with
        self.scaler = np.ones(n)  # AC_WPNav _track_scalar_dt (time constant ACCEL / JERK)
        self._vmax = np.zeros(n)  # cached speed limits along each leg
        self._version, self._dirty = -1, True
        # POSVEL
        self.in_pos = np.zeros((n, 3))
        self.in_vel = np.zeros((n, 3))
        self.in_acc = np.zeros((n, 3))
        self.in_time = np.zeros(n)

    # ---------------------------------------------------------------- starting a reference
    def path_limits(self, lim: Limits) -> tuple[FloatArr, FloatArr]:
        """Speed and acceleration limits along every vehicle's leg direction."""
        vmax = kinematic_limit(self.unit, lim.speed_h(), lim.vup, lim.vdn)
        amax = kinematic_limit(self.unit, lim.acc, lim.acc_z, lim.acc_z)
        return vmax, amax

    def start_path(self, i: int, origin: FloatArr, dest: FloatArr, lim: Limits) -> None:
        leg = dest - origin
        length = float(np.sqrt(leg @ leg))
        self.kind[i] = PATH
        self.origin[i], self.dest[i] = origin, dest
        self.unit[i] = leg / length if length > 1e-6 else 0.0
        self.pos[i], self.vel[i], self.acc[i] = origin, 0.0, 0.0
        self.tau[i] = self.s0[i] = self.s[i] = self.speed[i] = 0.0
        self.scaler[i] = 1.0
        self._dirty = True
        self._plan(i, lim, 0.0)

    def _plan(self, i: int, lim: Limits, v0: float) -> None:
        row = slice(i, i + 1)
        vmax = float(kinematic_limit(self.unit[row], lim.speed_h()[row], lim.vup[row],
                                     lim.vdn[row])[0])  # fmt: skip
        amax = float(kinematic_limit(self.unit[row], lim.acc[row], lim.acc_z[row],
                                     lim.acc_z[row])[0])  # fmt: skip
        leg = self.dest[i] - self.origin[i]
        remaining = float(np.sqrt(leg @ leg)) - float(self.s0[i])
        if vmax > 0 and amax > 0:
            self.prof.set(i, remaining, v0, vmax, amax, float(lim.jerk[i]))
        else:
            self.prof.set(i, 0.0, 0.0, 1.0, 1.0, 1.0)
        self.vplan[i] = vmax
        self.tau[i] = 0.0

    def start_posvel(
        self, i: int, pos: FloatArr, vel: FloatArr, t: float, acc: FloatArr | None = None
    ) -> None:
        """A new position+velocity(+acceleration) input (the caller initialised the target
        when switching)."""
        self.kind[i] = POSVEL
        self.in_pos[i], self.in_vel[i], self.in_time[i] = pos, vel, t
        self.in_acc[i] = 0.0 if acc is None else acc
        self.dest[i] = pos

    def start_pos(self, i: int, dest: FloatArr, start: FloatArr | None) -> None:
        """A GUIDED position target; ``start`` (the stopping point) when entering POS."""
        self.kind[i] = POS
        self.in_pos[i], self.in_vel[i], self.dest[i] = dest, 0.0, dest
        self.in_acc[i] = 0.0
        if start is not None:
            self.pos[i], self.vel[i], self.acc[i] = start, 0.0, 0.0

    def start_land(self, i: int, north: float, east: float) -> None:
        self.kind[i] = LAND
        self.dest[i] = (north, east, 0.0)
        self.pos[i, :2] = (north, east)
        self.vel[i, :2] = self.acc[i, :2] = 0.0

    # ---------------------------------------------------------------------- the step
    def update(
        self, dt: float, t: float, lim: Limits, pos: FloatArr, vel: FloatArr, active: BoolArr
    ) -> None:
        """Advance every active vehicle's reference by ``dt`` (``pos``/``vel``: estimates)."""
        kind = self.kind
        path = active & (kind == PATH)
        if path.any():
            self._update_path(dt, lim, pos, vel, path)
        posvel = active & (kind == POSVEL)
        pos_only = active & (kind == POS)
        if posvel.any() or pos_only.any():
            self._update_shaped(dt, t, lim, posvel, pos_only)
        land = active & (kind == LAND)
        if land.any():
            self._update_land(dt, lim, pos, land)

    def _update_path(
        self, dt: float, lim: Limits, pos: FloatArr, vel: FloatArr, rows: BoolArr
    ) -> None:
        if self._version != lim.version or self._dirty:
            self._vmax = kinematic_limit(self.unit, lim.vel_h, lim.vup, lim.vdn)
            self._version, self._dirty = lim.version, False
        moving = rows & (self.tau < self.prof.end)
        replan = np.flatnonzero(moving & (np.abs(self._vmax - self.vplan) > 1e-6))
        for i in replan.tolist():  # the speed limit changed mid-leg (DO_CHANGE_SPEED, params)
            self.s0[i] = self.s[i]
            self._plan(i, lim, float(self.speed[i]))
        u = self.unit
        err = np.einsum("ij,ij->i", self.pos - pos, u)
        along = np.einsum("ij,ij->i", vel, u)
        speed = self.speed
        target = np.where(
            speed > _EPS, 0.05 + (along - POSXY_P * err) / np.maximum(speed, _EPS), 1.0
        )
        target = np.minimum(np.maximum(target, 0.0), 1.0)
        scaler = self.scaler + (target - self.scaler) * (dt / lim.acc * lim.jerk)
        if rows.all():
            self.scaler = scaler
            self.tau = self.tau + scaler * dt
        else:
            self.scaler = np.where(rows, scaler, self.scaler)
            self.tau = np.where(rows, self.tau + scaler * dt, self.tau)
        s, v, a = self.prof.evaluate(self.tau)
        s += self.s0
        self.s, self.speed = s, v
        new_pos = self.origin + u * s[:, None]
        new_vel = u * v[:, None]
        new_acc = u * a[:, None]
        if rows.all():
            self.pos, self.vel, self.acc = new_pos, new_vel, new_acc
        else:
            self.pos[rows], self.vel[rows], self.acc[rows] = (
                new_pos[rows],
                new_vel[rows],
                new_acc[rows],
            )

    def _update_shaped(
        self, dt: float, t: float, lim: Limits, posvel: BoolArr, pos_only: BoolArr
    ) -> None:
        """AC_PosControl input shaping of the controller's target towards the input
        (input_pos_vel_accel_xy / _z for POSVEL, input_pos_xyz for POS)."""
        rows = posvel | pos_only
        stale = posvel & (t - self.in_time > lim.guid_timeout)
        if stale.any():
            self.in_vel[stale] = 0.0  # GUID_TIMEOUT: stop, hold the last target
            self.in_acc[stale] = 0.0
        r = rows[:, None]
        # the controller's target moves on with its own velocity and acceleration ...
        pos = self.pos + self.vel * dt + self.acc * (dt * dt / 2.0)
        vel = self.vel + self.acc * dt
        acc = self.acc.copy()
        v_xy, v_up, v_dn = lim.vel_h, lim.vup, lim.vdn
        if pos_only.any():  # speed limits for the straight line from the target to the input
            d = self.in_pos - pos
            u = d / np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), _EPS)[:, None]
            vmax = kinematic_limit(u, lim.vel_h, lim.vup, lim.vdn)
            vz = vmax * np.abs(u[:, 2])
            v_xy = np.where(pos_only, vmax * norm2(u), v_xy)
            v_up, v_dn = np.where(pos_only, vz, v_up), np.where(pos_only, vz, v_dn)
        # ... and is steered towards the input, jerk-limited (shape_pos_vel_accel_xy / _z);
        # a zero speed limit means none, as in AP_Math
        a_xy, jxy = lim.acc, PSC_JERK_XY
        e = self.in_pos[:, :2] - pos[:, :2]
        en = norm2(e)
        ac = a_xy * (1.0 - 1.0 / TIME_CONSTANT_RATIO)
        corr = sqrt_controller(en, jxy / (TIME_CONSTANT_RATIO * a_xy), ac, dt)
        corr = np.where(v_xy > 0, np.minimum(corr, v_xy), corr)
        vt = e * (corr / np.maximum(en, _EPS))[:, None] + self.in_vel[:, :2]
        at = (vt - vel[:, :2]) * (jxy / a_xy)[:, None] + self.in_acc[:, :2]
        at *= np.minimum(1.0, a_xy / np.maximum(norm2(at), _EPS))[:, None]
        da = at - acc[:, :2]
        acc[:, :2] += da * np.minimum(1.0, jxy * dt / np.maximum(norm2(da), _EPS))[:, None]
        az, jz = lim.acc_z, PSC_JERK_Z
        ez = self.in_pos[:, 2] - pos[:, 2]
        corr_z = sqrt_controller(ez, jz / (TIME_CONSTANT_RATIO * az), az * 0.75, dt)
        limited = (v_up > 0) & (v_dn > 0)
        corr_z = np.where(limited, np.minimum(np.maximum(corr_z, -v_dn), v_up), corr_z)
        vtz = corr_z + self.in_vel[:, 2]
        atz = np.clip((vtz - vel[:, 2]) * (jz / az) + self.in_acc[:, 2], -az, az)
        acc[:, 2] += np.clip(atz - acc[:, 2], -jz * dt, jz * dt)
        self.pos = np.where(r, pos, self.pos)
        self.vel = np.where(r, vel, self.vel)
        self.acc = np.where(r, acc, self.acc)
        # ArduCopter advances the input itself with its velocity and acceleration
        # (update_pos_vel_accel on the GUIDED targets) until the next message
        step = self.in_vel * dt + self.in_acc * (dt * dt / 2.0)
        self.in_pos = np.where(r, self.in_pos + step, self.in_pos)
        self.in_vel = np.where(r, self.in_vel + self.in_acc * dt, self.in_vel)
        self.dest = np.where(r, self.in_pos, self.dest)

    def _update_land(self, dt: float, lim: Limits, pos: FloatArr, rows: BoolArr) -> None:
        fast = np.maximum(np.where(lim.land_speed_high > 0, lim.land_speed_high, lim.vdn),
                          lim.land_speed)  # fmt: skip
        climb = sqrt_controller(LAND_ALT_LOW - pos[:, 2], POSZ_P, lim.acc_z, dt)
        climb = np.clip(climb, -fast, -lim.land_speed)
        z = self.pos[:, 2] + self.vel[:, 2] * dt + self.acc[:, 2] * (dt * dt / 2.0)
        vz = self.vel[:, 2] + self.acc[:, 2] * dt
        az, jz = lim.acc_z, PSC_JERK_Z
        atz = np.clip((climb - vz) * (jz / az), -az, az)
        new_az = self.acc[:, 2] + np.clip(atz - self.acc[:, 2], -jz * dt, jz * dt)
        self.pos[:, 2] = np.where(rows, z, self.pos[:, 2])
        self.vel[:, 2] = np.where(rows, vz, self.vel[:, 2])
        self.acc[:, 2] = np.where(rows, new_az, self.acc[:, 2])
