"""Point-mass kinematics for every vehicle at once (numpy, one row per vehicle).

Each airborne vehicle flies a straight leg from ``leg_start`` to ``target``: speed along the leg
is limited by the horizontal speed, the climb or descent rate (whichever binds first for the
leg's slope) and a braking profile so it stops at the target; a cross-track term pulls it back
onto the leg after a gust. Velocity changes are limited by the acceleration. Landing descends
at the land speed, a vehicle without thrust falls, and the ground stops everything.

Frame: per-vehicle north/east/up metres around its own pad (see :mod:`sitl._geo`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArr = npt.NDArray[np.float64]
BoolArr = npt.NDArray[np.bool_]
IntArr = npt.NDArray[np.intp]

GRAVITY = 9.81
CROSS_TRACK_GAIN = 0.8  # 1/s: how hard a vehicle pulls back onto its leg
APPROACH_GAIN = 1.5  # 1/s: proportional slow-down in the last metres
LAND_SLOW_BELOW_M = 10.0  # ArduCopter descends at LAND_SPEED below this height
GUST_TAU_S = 2.0
GPS_TAU_S = 10.0
_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class StepEvents:
    """Indices of vehicles to which something happened during one physics step."""

    arrived: IntArr
    touchdown: IntArr
    crashed: IntArr


class Kinematics:
    """State and limits of ``n`` point-mass vehicles; :meth:`step` advances them together."""

    def __init__(self, n: int, seed: int = 0) -> None:
        self.n = n
        self.pos: FloatArr = np.zeros((n, 3))
        self.vel: FloatArr = np.zeros((n, 3))
        self.target: FloatArr = np.zeros((n, 3))
        self.leg_start: FloatArr = np.zeros((n, 3))
        self.airborne: BoolArr = np.zeros(n, dtype=bool)
        self.motors: BoolArr = np.zeros(n, dtype=bool)
        self.landing: BoolArr = np.zeros(n, dtype=bool)
        self.watch: BoolArr = np.zeros(n, dtype=bool)
        self.radius: FloatArr = np.full(n, 2.0)
        self.vh: FloatArr = np.full(n, 10.0)
        self.vup: FloatArr = np.full(n, 2.5)
        self.vdn: FloatArr = np.full(n, 1.5)
        self.acc: FloatArr = np.full(n, 2.5)
        self.speed_cmd: FloatArr = np.zeros(n)
        self.land_speed: FloatArr = np.full(n, 0.5)
        self.land_speed_high: FloatArr = np.zeros(n)
        self.wind: FloatArr = np.zeros((n, 2))
        self.gust_sigma: FloatArr = np.zeros(n)
        self.gust: FloatArr = np.zeros((n, 2))
        self.gps_sigma: FloatArr = np.zeros(n)
        self.gps_err: FloatArr = np.zeros((n, 3))
        self.yaw: FloatArr = np.zeros(n)
        self._rng = np.random.default_rng(seed)

    # ----------------------------------------------------------------- commands (one vehicle)
    def fly_to(self, i: int, north: float, east: float, up: float, radius: float = -1.0) -> None:
        """Start a straight leg from where vehicle ``i`` is now to the given point."""
        self.leg_start[i] = self.pos[i]
        self.target[i] = (north, east, up)
        self.landing[i] = False
        self.watch[i] = radius > 0
        if radius > 0:
            self.radius[i] = radius

    def hold(self, i: int) -> None:
        """Hold the current position (stop, without an arrival event)."""
        self.fly_to(i, *self.pos[i])

    def land(self, i: int, north: float | None = None, east: float | None = None) -> None:
        """Descend at the land speed until the ground, over ``north``/``east`` (default: here)."""
        self.target[i, :2] = self.pos[i, :2]
        if north is not None and east is not None:
            self.target[i, :2] = (north, east)
        self.target[i, 2] = 0.0
        self.leg_start[i] = self.pos[i]
        self.landing[i] = True
        self.watch[i] = False

    def place_on_ground(self, i: int) -> None:
        self.pos[i, 2] = 0.0
        self.vel[i] = 0.0
        self.airborne[i] = False
        self.landing[i] = False
        self.watch[i] = False
        self.target[i] = self.pos[i]

    # ----------------------------------------------------------------------------- step
    def step(self, dt: float) -> StepEvents:
        """Advance every vehicle by ``dt`` simulated seconds."""
        pos, vel = self.pos, self.vel
        active = self.airborne & self.motors
        falling = self.airborne & ~self.motors
        nav = active & ~self.landing
        landing = active & self.landing

        v_des = np.zeros_like(vel)
        d = self.target - pos
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        if nav.any():
            safe = np.maximum(dist, _EPS)
            unit = d / safe[:, None]
            uh = np.hypot(unit[:, 0], unit[:, 1])
            uu = unit[:, 2]
            vh = np.where(self.speed_cmd > 0, self.speed_cmd, self.vh)
            lim_h = vh / np.maximum(uh, _EPS)
            lim_v = np.where(uu >= 0, self.vup, self.vdn) / np.maximum(np.abs(uu), _EPS)
            brake = np.sqrt(2.0 * self.acc * dist) * 0.95
            speed = np.minimum(np.minimum(lim_h, lim_v), np.minimum(brake, APPROACH_GAIN * dist))
            v_nav = unit * speed[:, None]
            leg = self.target - self.leg_start
            leg_len2 = np.einsum("ij,ij->i", leg, leg)
            rel = pos - self.leg_start
            tau = np.clip(np.einsum("ij,ij->i", rel, leg) / np.maximum(leg_len2, _EPS), 0.0, 1.0)
            closest = self.leg_start + leg * tau[:, None]
            v_nav += CROSS_TRACK_GAIN * (closest - pos) * (leg_len2 > 1.0)[:, None]
            nav_h = np.hypot(v_nav[:, 0], v_nav[:, 1])
            shrink = np.minimum(1.0, vh / np.maximum(nav_h, _EPS))
            v_nav[:, 0] *= shrink
            v_nav[:, 1] *= shrink
            v_nav[:, 2] = np.clip(v_nav[:, 2], -self.vdn, self.vup)
            v_des[nav] = v_nav[nav]
        if landing.any():
            v_land = np.zeros_like(vel)
            v_land[:, :2] = APPROACH_GAIN * d[:, :2]
            high = np.where(self.land_speed_high > 0, self.land_speed_high, self.vdn)
            v_land[:, 2] = -np.where(pos[:, 2] > LAND_SLOW_BELOW_M, high, self.land_speed)
            v_des[landing] = v_land[landing]

        # acceleration limit on the 3-D velocity change (keeps the direction: straight legs)
        dv = v_des - vel
        step_max = self.acc * dt
        dv_norm = np.sqrt(np.einsum("ij,ij->i", dv, dv))
        dv *= np.minimum(1.0, step_max / np.maximum(dv_norm, _EPS))[:, None]
        new_vel = np.where(active[:, None], vel + dv, 0.0)
        if falling.any():
            fall = vel.copy()
            fall[:, :2] *= 1.0 - min(0.5 * dt, 1.0)
            fall[:, 2] = np.maximum(fall[:, 2] - GRAVITY * dt, -25.0)
            new_vel[falling] = fall[falling]
        vel[:] = new_vel

        if self.gust_sigma.any():
            a = dt / GUST_TAU_S
            noise = self._rng.standard_normal((self.n, 2))
            self.gust += -self.gust * a + self.gust_sigma[:, None] * np.sqrt(2 * a) * noise
            self.gust[~self.airborne] = 0.0
        moving = self.airborne[:, None]
        pos[:, :2] += np.where(moving, vel[:, :2] + self.gust, 0.0) * dt
        pos[:, 2] += np.where(self.airborne, vel[:, 2], 0.0) * dt

        if self.gps_sigma.any():
            a = dt / GPS_TAU_S
            noise = self._rng.standard_normal((self.n, 3))
            self.gps_err += -self.gps_err * a + self.gps_sigma[:, None] * np.sqrt(2 * a) * noise

        speed_h = np.hypot(vel[:, 0], vel[:, 1])
        turning = speed_h > 0.3
        self.yaw[turning] = np.arctan2(vel[turning, 1], vel[turning, 0])

        # ground contact
        below = self.airborne & (pos[:, 2] <= 0.0) & (vel[:, 2] < 0.0)
        settled = nav & (pos[:, 2] < 0.05) & (self.target[:, 2] <= 0.05) & (speed_h < 0.5)
        ground = below | settled
        crashed = ground & falling
        touchdown = ground & ~falling
        if ground.any():
            pos[ground, 2] = 0.0
            vel[ground] = 0.0
            self.airborne[ground] = False
            self.landing[ground] = False
            self.watch[ground] = False
            self.gust[ground] = 0.0

        dist_now = np.sqrt(np.einsum("ij,ij->i", self.target - pos, self.target - pos))
        arrived = self.watch & nav & self.airborne & (dist_now < self.radius)
        self.watch[arrived] = False
        return StepEvents(
            arrived=np.flatnonzero(arrived),
            touchdown=np.flatnonzero(touchdown),
            crashed=np.flatnonzero(crashed),
        )
