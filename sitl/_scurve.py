"""Jerk-limited speed profiles along a straight leg (ArduCopter's S-curve waypoint legs).

A profile takes a vehicle from speed ``v0`` to rest over ``length`` metres: the speed ramps
to a cruise speed (at most ``vmax``), holds it, and ramps down to zero, every ramp limited by
the acceleration ``accel`` and the jerk ``jerk`` (acceleration changes linearly, so the ramps
are S-shaped). It is seven constant-jerk segments; each vehicle's segments are one row of the
arrays, so many profiles are evaluated together with array operations. Planning is per
vehicle (when a leg starts or its speed limit changes), evaluation is vectorised.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArr = npt.NDArray[np.float64]
SEGMENTS = 7


def ramp(v0: float, v1: float, accel: float, jerk: float) -> tuple[float, float, float]:
    """Jerk-limited change of speed ``v0 -> v1``: (jerk time, constant-accel time, distance).

    The acceleration rises at ``jerk`` to at most ``accel``, holds, and falls back to zero; the
    speed profile is symmetric, so the distance is the mean speed times the duration.
    """
    dv = abs(v1 - v0)
    if dv <= 0.0:
        return 0.0, 0.0, 0.0
    if dv >= accel * accel / jerk:
        tj, ta = accel / jerk, dv / accel - accel / jerk
    else:
        tj, ta = math.sqrt(dv / jerk), 0.0
    return tj, ta, 0.5 * (v0 + v1) * (2.0 * tj + ta)


def plan(
    length: float, v0: float, vmax: float, accel: float, jerk: float
) -> tuple[list[float], list[float]]:
    """Durations and jerks of the seven segments from speed ``v0`` to rest over ``length``.

    The cruise speed is the highest one (up to ``vmax``) that still stops within ``length``.
    A vehicle too fast to stop in time brakes at once (the profile then ends past ``length``;
    the caller clamps the path there).
    """
    v0 = max(v0, 0.0)
    if length <= 0.0 and v0 <= 0.0:
        return [0.0] * SEGMENTS, [0.0] * SEGMENTS

    def total(vc: float) -> float:
        return ramp(v0, vc, accel, jerk)[2] + ramp(vc, 0.0, accel, jerk)[2]

    if v0 > vmax and total(vmax) <= length:
        vc = vmax
    elif v0 > vmax or total(v0) >= length:
        vc = v0  # brake now
    else:
        lo, hi = v0, vmax
        if total(hi) <= length:
            lo = hi
        else:
            for _ in range(48):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if total(mid) <= length else (lo, mid)
        vc = lo
    tj1, ta1, d1 = ramp(v0, vc, accel, jerk)
    tj3, ta3, d3 = ramp(vc, 0.0, accel, jerk)
    cruise = (length - d1 - d3) / vc if vc > 1e-9 else 0.0
    sign = 1.0 if vc >= v0 else -1.0
    durations = [tj1, ta1, tj1, max(cruise, 0.0), tj3, ta3, tj3]
    jerks = [sign * jerk, 0.0, -sign * jerk, 0.0, -jerk, 0.0, jerk]
    return durations, jerks


class Profiles:
    """One S-curve profile per row; :meth:`evaluate` gives distance, speed and acceleration."""

    def __init__(self, n: int) -> None:
        self.start: FloatArr = np.zeros((n, SEGMENTS))  # segment start times
        self.s: FloatArr = np.zeros((n, SEGMENTS))  # state at each segment start
        self.v: FloatArr = np.zeros((n, SEGMENTS))
        self.a: FloatArr = np.zeros((n, SEGMENTS))
        self.j: FloatArr = np.zeros((n, SEGMENTS))
        self.end: FloatArr = np.zeros(n)  # duration of the whole profile
        self.length: FloatArr = np.zeros(n)
        self._rows = np.arange(n)

    def set(self, i: int, length: float, v0: float, vmax: float, accel: float, jerk: float) -> None:
        durations, jerks = plan(length, v0, vmax, accel, jerk)
        t = s = a = 0.0
        v = max(v0, 0.0)
        for k, (d, jk) in enumerate(zip(durations, jerks, strict=True)):
            self.start[i, k], self.s[i, k], self.v[i, k], self.a[i, k] = t, s, v, a
            self.j[i, k] = jk
            s += v * d + a * d * d / 2.0 + jk * d**3 / 6.0
            v += a * d + jk * d * d / 2.0
            a += jk * d
            t += d
        self.end[i] = t
        self.length[i] = max(length, 0.0)

    def evaluate(self, tau: FloatArr) -> tuple[FloatArr, FloatArr, FloatArr]:
        """Distance along the leg, speed and acceleration at profile time ``tau`` (per row)."""
        tt = np.minimum(tau, self.end)
        k = np.count_nonzero(tt[:, None] >= self.start[:, 1:], axis=1)
        r = self._rows
        d = tt - self.start[r, k]
        jk, ak, vk = self.j[r, k], self.a[r, k], self.v[r, k]
        s = self.s[r, k] + d * (vk + d * (ak / 2.0 + d * jk / 6.0))
        v = vk + d * (ak + d * jk / 2.0)
        a = ak + d * jk
        done = tau >= self.end
        s = np.where(done, self.length, np.minimum(s, self.length))
        v = np.where(done, 0.0, np.maximum(v, 0.0))
        a = np.where(done, 0.0, a)
        return s, v, a
