"""ArduCopter's position controller (AC_PosControl, 4.5 default gains) for every vehicle at once.

Horizontal: the position error becomes a velocity correction through a square-root controller
(PSC_POSXY_P, limited by WPNAV_ACCEL; the error is capped at the distance from which
WPNAV_SPEED can be stopped), added to the reference velocity; the velocity error goes through
a PID (PSC_VELXY_P/I/D with their 5 Hz filters and IMAX, integrator anti-windup along the
saturated direction) plus the reference acceleration, and the demand is limited by the lean
angle (ANGLE_MAX, g·tan) keeping the cross-track part first (``limit_accel_xy``).
Vertical: PSC_POSZ_P (square root, WPNAV_ACCEL_Z) and PSC_VELZ_P give an acceleration target;
the PSC_ACCZ PI loop turns it into thrust against the measured acceleration (gains converted
from throttle units with the SITL frame's hover throttle). The controller sees what a real one
sees: the *estimated* position (true position plus GPS error) and the velocity.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArr = npt.NDArray[np.float64]
BoolArr = npt.NDArray[np.bool_]

GRAVITY = 9.80665
POSXY_P = 1.0
VELXY_P, VELXY_I, VELXY_D = 2.0, 1.0, 0.5
VELXY_IMAX = 10.0  # m/s² (PSC_VELXY_IMAX 1000 cm/s²)
VELXY_FILT_HZ = VELXY_FILT_D_HZ = 5.0
POSZ_P = 1.0
VELZ_P = 5.0
VELZ_FILT_HZ = 5.0
ACCZ_FILT_HZ = 20.0
HOVER_THROTTLE = 0.39  # MOT_THST_HOVER of ArduPilot's SITL quad
_THRUST_PER_UNIT = 0.1 * GRAVITY / HOVER_THROTTLE  # m/s² of thrust per (cm/s² gain × 1e-3)
ACCZ_KP = 0.5 * _THRUST_PER_UNIT  # PSC_ACCZ_P 0.5, in m/s² of thrust per m/s² of error
ACCZ_KI = 1.0 * _THRUST_PER_UNIT  # PSC_ACCZ_I 1.0
ACCZ_IMAX = 0.8 * GRAVITY / HOVER_THROTTLE  # PSC_ACCZ_IMAX 800 (0.8 of full throttle)
THRUST_UP_MAX = GRAVITY * (1.0 / HOVER_THROTTLE - 1.0)  # full throttle, relative to hover
THRUST_DN_MAX = -GRAVITY * (1.0 - 0.15 / HOVER_THROTTLE)  # MOT_SPIN_MIN 0.15
_EPS = 1e-9


def _zeros(n: int, *shape: int) -> FloatArr:
    return np.zeros((n, *shape))


@dataclass
class Limits:
    """Per-vehicle speed/acceleration limits (m/s, m/s², m/s³, rad, s): the WPNAV_* etc."""

    n: int
    vh: FloatArr = field(init=False)
    vup: FloatArr = field(init=False)
    vdn: FloatArr = field(init=False)
    acc: FloatArr = field(init=False)
    acc_z: FloatArr = field(init=False)
    jerk: FloatArr = field(init=False)
    angle_max: FloatArr = field(init=False)
    speed_cmd: FloatArr = field(init=False)
    land_speed: FloatArr = field(init=False)
    land_speed_high: FloatArr = field(init=False)
    guid_timeout: FloatArr = field(init=False)
    vel_h: FloatArr = field(init=False)  # derived (see refresh)
    err_xy: FloatArr = field(init=False)
    err_up: FloatArr = field(init=False)
    err_dn: FloatArr = field(init=False)
    lean_acc_max: FloatArr = field(init=False)

    def __post_init__(self) -> None:
        n = self.n
        self.vh, self.vup, self.vdn = np.full(n, 10.0), np.full(n, 2.5), np.full(n, 1.5)
        self.acc, self.acc_z, self.jerk = np.full(n, 2.5), np.full(n, 1.0), np.full(n, 1.0)
        self.angle_max = np.full(n, math.radians(30.0))
        self.speed_cmd = np.zeros(n)
        self.land_speed, self.land_speed_high = np.full(n, 0.5), np.zeros(n)
        self.guid_timeout = np.full(n, 3.0)

        self._key = b""
        self.version = 0  # changes whenever a limit changed (see :meth:`refresh`)
        self.refresh()

    def speed_h(self) -> FloatArr:
        """Horizontal speed limit: WPNAV_SPEED, or the DO_CHANGE_SPEED/RTL_SPEED override."""
        return np.where(self.speed_cmd > 0, self.speed_cmd, self.vh)

    def refresh(self) -> None:
        """Recompute the derived limits if any limit array changed since the last call.

        Callers set the arrays in place (``k.vh[i] = ...``); comparing their bytes is much
        cheaper than recomputing every derived limit every step.
        """
        arrays = (self.vh, self.vup, self.vdn, self.acc, self.acc_z, self.angle_max,
                  self.speed_cmd)  # fmt: skip
        key = b"".join(a.tobytes() for a in arrays)
        if key == self._key:
            return
        self._key = key
        self.version += 1
        self.vel_h = self.speed_h()
        self.err_xy = stopping_distance(self.vel_h, POSXY_P, self.acc)
        self.err_up = stopping_distance(self.vup, POSZ_P, self.acc_z)
        self.err_dn = stopping_distance(self.vdn, POSZ_P, self.acc_z)
        self.lean_acc_max = GRAVITY * np.tan(self.angle_max)


def sqrt_controller(err: Any, p: Any, lim: Any, dt: float) -> Any:
    """AP_Math sqrt_controller: ``p * err`` near zero, ``sqrt(2·lim·|err|)`` further out."""
    mag = np.abs(err)
    lin = lim / (p * p)
    rate = np.where(mag > lin, np.sqrt(2.0 * lim * np.maximum(mag - lin / 2.0, 0.0)), mag * p)
    if dt > 0:
        rate = np.minimum(rate, mag / dt)  # never overshoot the error in one step
    return np.copysign(rate, err)


def stopping_distance(v: Any, p: float, accel: Any) -> Any:
    """AP_Math inv_sqrt_controller: the error from which ``sqrt_controller`` asks for ``v``."""
    v = np.abs(v)
    return np.where(v < accel / p, v / p, accel / (2.0 * p * p) + v * v / (2.0 * accel))


def norm2(x: FloatArr) -> FloatArr:
    return np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1])


def limit_accel_xy(vel: FloatArr, accel: FloatArr, amax: FloatArr) -> tuple[FloatArr, BoolArr]:
    """Limit ``accel`` to ``amax`` keeping the part across ``vel`` first (AP_Math)."""
    an = norm2(accel)
    over = an > amax
    if not over.any():
        return accel, over
    vn = norm2(vel)
    u = vel / np.maximum(vn, _EPS)[:, None]
    along = accel[:, 0] * u[:, 0] + accel[:, 1] * u[:, 1]
    cross = accel - u * along[:, None]
    cn = norm2(cross)
    cross_scaled = cross * np.minimum(1.0, amax / np.maximum(cn, _EPS))[:, None]
    along_max = np.sqrt(np.maximum(amax * amax - np.minimum(cn, amax) ** 2, 0.0))
    along = np.clip(along, -along_max, along_max)
    prioritised = cross_scaled + u * along[:, None]
    simple = accel * (amax / np.maximum(an, _EPS))[:, None]
    limited = np.where((vn > _EPS)[:, None], prioritised, simple)
    return np.where(over[:, None], limited, accel), over


@functools.lru_cache(maxsize=64)
def _alpha(dt: float, hz: float) -> float:
    """Low-pass filter coefficient (AP LowPassFilter) for a step ``dt`` at ``hz``."""
    rc = 1.0 / (2.0 * math.pi * hz)
    return dt / (dt + rc)


class PosControl:
    """Controller state (filters, integrators) of ``n`` vehicles; :meth:`update` runs it."""

    def __init__(self, n: int) -> None:
        self.ev_xy = _zeros(n, 2)  # filtered velocity error
        self.d_xy = _zeros(n, 2)  # filtered derivative of it
        self.i_xy = _zeros(n, 2)  # integrator (m/s²)
        self.limit_xy = _zeros(n, 2)  # direction in which the output saturated
        self.ev_z = np.zeros(n)
        self.ea_z = np.zeros(n)  # filtered vertical acceleration error
        self.i_az = np.zeros(n)  # accel-z integrator (m/s² of thrust)
        self.fresh = np.ones(n, dtype=bool)  # filters restart on the next update

    def reset(self, i: int, accel_xy: FloatArr | None, thrust_z: float | None) -> None:
        """Re-initialise vehicle ``i`` so its current lean / thrust carries on smoothly."""
        self.fresh[i] = True
        if accel_xy is not None:
            self.i_xy[i] = accel_xy  # AC_PosControl::init_xy_controller: I = current accel
            self.limit_xy[i] = 0.0
        if thrust_z is not None:
            self.i_az[i] = thrust_z

    def update(
        self,
        dt: float,
        lim: Limits,
        ref_pos: FloatArr,
        ref_vel: FloatArr,
        ref_acc: FloatArr,
        pos: FloatArr,
        vel: FloatArr,
        acc_z: FloatArr,
        drag: BoolArr,
    ) -> tuple[FloatArr, FloatArr]:
        """Horizontal acceleration demand (n, 2) and thrust relative to hover (n,).

        Where the position error exceeds its limit it is capped; rows in ``drag`` (a shaped
        target the controller owns: posvel, land) have their target pulled to the cap, as
        AC_P_2D/AC_P_1D do.
        """
        fresh = self.fresh
        # --- horizontal position -> velocity
        e = ref_pos[:, :2] - pos[:, :2]
        en = norm2(e)
        emax = lim.err_xy
        over = en > emax
        if over.any():
            e = e * np.where(over, emax / np.maximum(en, _EPS), 1.0)[:, None]
            pull = over & drag
            ref_pos[pull, :2] = pos[pull, :2] + e[pull]
            en = np.minimum(en, emax)
        rate = sqrt_controller(en, POSXY_P, lim.acc, dt)
        vt = e * (rate / np.maximum(en, _EPS))[:, None] + ref_vel[:, :2]
        # --- horizontal velocity PID -> acceleration
        err = vt - vel[:, :2]
        ev = self.ev_xy + _alpha(dt, VELXY_FILT_HZ) * (err - self.ev_xy)
        ev[fresh] = err[fresh]
        deriv = (ev - self.ev_xy) / dt
        d = self.d_xy + _alpha(dt, VELXY_FILT_D_HZ) * (deriv - self.d_xy)
        d[fresh] = 0.0
        self.ev_xy, self.d_xy = ev, d
        delta = ev * (VELXY_I * dt)
        i_old = norm2(self.i_xy)
        i_new = self.i_xy + delta
        push = (delta[:, 0] * self.limit_xy[:, 0] + delta[:, 1] * self.limit_xy[:, 1]) > 0
        cap = np.where(push, np.minimum(i_old, VELXY_IMAX), VELXY_IMAX)
        i_len = norm2(i_new)
        self.i_xy = i_new * np.minimum(1.0, cap / np.maximum(i_len, _EPS))[:, None]
        demand = VELXY_P * ev + self.i_xy + VELXY_D * d + ref_acc[:, :2]
        accel, limited = limit_accel_xy(ref_vel[:, :2], demand, lim.lean_acc_max)
        self.limit_xy = np.where(limited[:, None], demand, 0.0)
        # --- vertical position -> velocity -> acceleration
        ez = ref_pos[:, 2] - pos[:, 2]
        ezc = np.minimum(np.maximum(ez, -lim.err_dn), lim.err_up)
        pull_z = drag & (ezc != ez)
        if pull_z.any():
            ref_pos[pull_z, 2] = pos[pull_z, 2] + ezc[pull_z]
        vzt = np.minimum(np.maximum(sqrt_controller(ezc, POSZ_P, lim.acc_z, dt), -lim.vdn), lim.vup)
        errz = vzt + ref_vel[:, 2] - vel[:, 2]
        evz = self.ev_z + _alpha(dt, VELZ_FILT_HZ) * (errz - self.ev_z)
        self.ev_z = np.where(fresh, errz, evz)
        az_target = VELZ_P * self.ev_z + ref_acc[:, 2]
        # --- vertical acceleration PI -> thrust
        erra = az_target - acc_z
        ea = self.ea_z + _alpha(dt, ACCZ_FILT_HZ) * (erra - self.ea_z)
        self.ea_z = np.where(fresh, erra, ea)
        self.i_az = np.minimum(
            np.maximum(self.i_az + ACCZ_KI * dt * self.ea_z, -ACCZ_IMAX), ACCZ_IMAX
        )
        thrust = np.minimum(
            np.maximum(ACCZ_KP * self.ea_z + self.i_az, THRUST_DN_MAX), THRUST_UP_MAX
        )
        self.fresh[:] = False
        return accel, thrust
