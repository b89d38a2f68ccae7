"""Multicopter flight physics and autopilot control loop for every vehicle at once (numpy).

Per vehicle (one row of each array), every control step:

1. the reference (:mod:`sitl._wpnav`: a GUIDED position target through the position
   controller's input shaping, an S-curve waypoint leg from the stopping point, a streamed
   position+velocity target, or a LAND descent) advances;
2. the position controller (:mod:`sitl._poscontrol`, ArduCopter's AC_PosControl with its
   default gains) turns the reference and the *estimated* state (true position plus GPS
   error) into a lean (horizontal acceleration) and a thrust demand;
3. the airframe follows: the lean with a first-order attitude lag, the thrust with a motor
   lag; aerodynamic drag acts on the air-relative velocity (velocity minus wind, the wind
   being the steady SIM_WIND_* vector plus Ornstein–Uhlenbeck turbulence of standard
   deviation SIM_WIND_TURB), so a steady wind is a force the integrators have to learn;
4. a vehicle without thrust falls (gravity and drag); the ground stops everything.

The 20 Hz simulation step is split into control steps of at most :data:`SUBSTEP` seconds.
Frame: per-vehicle north/east/up metres around its own pad (see :mod:`sitl._geo`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sitl._noise import mix_seeds, normals
from sitl._poscontrol import GRAVITY, POSXY_P, POSZ_P, Limits, PosControl, stopping_distance
from sitl._wpnav import LAND, PATH, POS, POSVEL, Reference

FloatArr = npt.NDArray[np.float64]
BoolArr = npt.NDArray[np.bool_]
IntArr = npt.NDArray[np.intp]

SUBSTEP = 0.05  # s: longest control/physics step (the 20 Hz simulation step)
ATTITUDE_TAU_S = 0.2  # lean follows the demand (ATC_INPUT_TC 0.15 s plus the rate loops)
MOTOR_TAU_S = 0.05  # thrust follows the demand
DRAG_LINEAR = 0.2  # 1/s: rotor (momentum) drag, as ArduPilot's SITL frame has
DRAG_QUAD = 0.016  # 1/m: body drag; with the linear term 10 m/s needs a 20° lean
TURB_TAU_S = 2.0  # turbulence correlation time
TURB_VERTICAL = 0.6  # vertical / horizontal turbulence sigma (Dryden, 30-110 m)
GPS_TAU_S = 10.0
WIND_EST_TAU_S = 5.0  # the EKF's wind estimate lags the true wind (drag fusion only)
STOP_UP_MAX, STOP_DN_MAX = 3.0, 2.0  # AC_PosControl stopping point z limits (m)
_EPS = 1e-9
_NONE: IntArr = np.zeros(0, dtype=np.intp)


@dataclass(frozen=True, slots=True)
class StepEvents:
    """Indices of vehicles to which something happened during one physics step."""

    arrived: IntArr
    touchdown: IntArr
    crashed: IntArr


class Kinematics:
    """State, limits and autopilot of ``n`` multicopters; :meth:`step` advances them together."""

    def __init__(self, n: int, seed: int = 0) -> None:
        self.n = n
        self.t = 0.0
        self.lim = Limits(n)
        lim = self.lim
        self.vh, self.vup, self.vdn, self.acc = lim.vh, lim.vup, lim.vdn, lim.acc
        self.acc_z, self.jerk, self.angle_max = lim.acc_z, lim.jerk, lim.angle_max
        self.speed_cmd, self.guid_timeout = lim.speed_cmd, lim.guid_timeout
        self.land_speed, self.land_speed_high = lim.land_speed, lim.land_speed_high
        self.pos: FloatArr = np.zeros((n, 3))
        self.vel: FloatArr = np.zeros((n, 3))
        self.ref = Reference(n)
        self.ctl = PosControl(n)
        self.airborne: BoolArr = np.zeros(n, dtype=bool)
        self.motors: BoolArr = np.zeros(n, dtype=bool)
        self.landing: BoolArr = np.zeros(n, dtype=bool)
        self.watch: BoolArr = np.zeros(n, dtype=bool)
        self.vertical: BoolArr = np.zeros(n, dtype=bool)  # arrival judged on altitude only
        self.radius: FloatArr = np.full(n, 2.0)
        self.lean_acc: FloatArr = np.zeros((n, 2))  # horizontal thrust acceleration
        self.thrust: FloatArr = np.zeros(n)  # vertical thrust acceleration minus gravity
        self.accel_z: FloatArr = np.zeros(n)  # measured vertical acceleration
        self.wind: FloatArr = np.zeros((n, 2))  # steady wind, north/east m/s (blowing to)
        self.gust_sigma: FloatArr = np.zeros(n)  # SIM_WIND_TURB
        self.gust: FloatArr = np.zeros((n, 3))  # turbulence part of the wind
        self.wind_est: FloatArr = np.zeros((n, 2))  # the autopilot's wind estimate
        self.wind_fusion: BoolArr = np.zeros(n, dtype=bool)  # EKF3 drag fusion configured
        self.gps_sigma: FloatArr = np.zeros(n)
        self.gps_err: FloatArr = np.zeros((n, 3))  # estimate minus truth
        self.yaw: FloatArr = np.zeros(n)
        self._keys = mix_seeds(seed * 1_000_003 + np.arange(n) + 1)
        self._counter = 0

    @property
    def target(self) -> FloatArr:
        """Where each vehicle is going: leg end, posvel target, landing point."""
        return self.ref.dest

    @property
    def leg_start(self) -> FloatArr:
        """Start of each vehicle's current leg (its stopping point when the leg was given)."""
        return self.ref.origin

    def seed_vehicle(self, i: int, seed: int) -> None:
        """Vehicle ``i``'s turbulence and GPS error come from ``seed`` alone."""
        self._keys[i] = mix_seeds([seed])[0]

    # ------------------------------------------------------------------ estimates
    def estimate(self, i: int) -> FloatArr:
        """What the autopilot believes its position is (true position plus GPS error)."""
        out: FloatArr = self.pos[i] + self.gps_err[i]
        return out

    def air_velocity(self, i: int) -> FloatArr:
        """Velocity relative to the air (steady wind plus turbulence)."""
        out: FloatArr = self.vel[i] - self.gust[i]
        out[:2] -= self.wind[i]
        return out

    def stopping_point(self, i: int) -> FloatArr:
        """AC_PosControl stopping point: where braking at the accel limit from now ends."""
        p = self.estimate(i)
        v = self.vel[i]
        vh = math.hypot(v[0], v[1])
        out = p.copy()
        if vh > 1e-6:
            limit = float(self.lim.speed_h()[i])
            d = float(stopping_distance(min(vh, limit), POSXY_P, float(self.acc[i])))
            out[:2] += v[:2] * (d / vh)
        dz = float(stopping_distance(v[2], POSZ_P, float(self.acc_z[i])))
        out[2] += min(dz, STOP_UP_MAX) if v[2] >= 0 else -min(dz, STOP_DN_MAX)
        return out

    # ----------------------------------------------------------- commands (one vehicle)
    def _engage(self, i: int, *, xy: bool = True, z: bool = True) -> None:
        """(Re)initialise the controller so the current lean and thrust carry on."""
        self.ctl.reset(i, self.lean_acc[i] if xy else None, float(self.thrust[i]) if z else None)

    def fly_to(
        self, i: int, north: float, east: float, up: float, radius: float = -1.0,
        *, vertical: bool = False,
    ) -> None:  # fmt: skip
        """A straight leg from the vehicle's stopping point to the given point.

        ``radius > 0`` asks for an arrival event within that distance (of the altitude only
        when ``vertical``).
        """
        origin = self.stopping_point(i) if self.airborne[i] else self.estimate(i)
        self._engage(i)
        self.ref.start_path(i, origin, np.array([north, east, up], dtype=float), self.lim)
        self.landing[i] = False
        self.watch[i] = radius > 0
        self.vertical[i] = vertical
        if radius > 0:
            self.radius[i] = radius

    def goto(self, i: int, north: float, east: float, up: float) -> None:
        """GUIDED position target (ArduCopter position control with input shaping): from the
        stopping point when position control starts, else from the current target."""
        start = None
        if self.ref.kind[i] != POS:
            self._engage(i)
            start = self.stopping_point(i)
        self.ref.start_pos(i, np.array([north, east, up], dtype=float), start)
        self.landing[i] = self.watch[i] = False

    def hold(self, i: int) -> None:
        """Brake to the stopping point and hold it (without an arrival event)."""
        self.fly_to(i, *self.stopping_point(i))

    def fly_posvel(self, i: int, pos: FloatArr, vel: FloatArr, acc: FloatArr | None = None) -> None:
        """GUIDED position+velocity(+acceleration) target: ``pos`` (n, e, up) advances at
        ``vel`` (m/s), which changes at ``acc`` (m/s²)."""
        ref = self.ref
        if ref.kind[i] != POSVEL:
            self._engage(i)  # ArduCopter posvelaccel_control_start: target = current state
            ref.pos[i], ref.vel[i], ref.acc[i] = self.estimate(i), self.vel[i], 0.0
        a = None if acc is None else np.asarray(acc, dtype=float)
        ref.start_posvel(i, np.asarray(pos, dtype=float), np.asarray(vel, dtype=float), self.t, a)
        self.landing[i] = self.watch[i] = False

    def fly_velocity(self, i: int, vel: FloatArr) -> None:
        """GUIDED velocity target: a posvel target that starts from the current target."""
        start = self.ref.in_pos[i] if self.ref.kind[i] == POSVEL else self.estimate(i)
        self.fly_posvel(i, start.copy(), vel)

    def land(self, i: int, north: float | None = None, east: float | None = None) -> None:
        """Descend at the land speed until the ground, over ``north``/``east`` (default: the
        stopping point)."""
        if north is None or east is None:
            north, east = (float(x) for x in self.stopping_point(i)[:2])
        self._engage(i, z=False)
        self.ref.start_land(i, north, east)
        self.landing[i] = True
        self.watch[i] = False

    def place_on_ground(self, i: int) -> None:
        self.pos[i, 2] = 0.0
        self.vel[i] = 0.0
        self.airborne[i] = False
        self.landing[i] = False
        self.watch[i] = False
        self.ref.start_path(i, self.pos[i].copy(), self.pos[i].copy(), self.lim)
        self._settle(np.array([i]))

    def _settle(self, rows: IntArr | BoolArr) -> None:
        """Reset the airframe state of vehicles standing on the ground."""
        self.vel[rows] = 0.0
        self.lean_acc[rows] = 0.0
        self.thrust[rows] = 0.0
        self.accel_z[rows] = 0.0
        self.gust[rows] = 0.0

    # ----------------------------------------------------------------------------- step
    def _disturb(self, dt: float) -> None:
        """Turbulence, GPS error and the wind estimate (once per simulation step)."""
        self._counter += 1
        if self.gust_sigma.any() or self.gps_sigma.any():
            z = normals(self._keys, self._counter, 6)
            a = math.exp(-dt / TURB_TAU_S)
            sig = self.gust_sigma[:, None] * np.array([1.0, 1.0, TURB_VERTICAL])
            self.gust = a * self.gust + sig * math.sqrt(1.0 - a * a) * z[:, :3]
            self.gust[~self.airborne] = 0.0
            b = math.exp(-dt / GPS_TAU_S)
            self.gps_err = b * self.gps_err + (
                self.gps_sigma[:, None] * math.sqrt(1.0 - b * b) * z[:, 3:]
            )
        learning = self.wind_fusion & self.airborne  # EKF3 fuses drag only in flight
        if learning.any():
            c = 1.0 - math.exp(-dt / WIND_EST_TAU_S)
            est = self.wind_est + c * (self.wind + self.gust[:, :2] - self.wind_est)
            self.wind_est[learning] = est[learning]

    def step(self, dt: float) -> StepEvents:
        """Advance every vehicle by ``dt`` simulated seconds."""
        self.lim.refresh()
        self._disturb(dt)
        if not self.airborne.any():  # a parked fleet costs almost nothing
            self.t += dt
            return StepEvents(arrived=_NONE, touchdown=_NONE, crashed=_NONE)
        subs = max(1, math.ceil(dt / SUBSTEP - 1e-9))
        h = dt / subs
        wind3 = np.column_stack([self.wind + self.gust[:, :2], self.gust[:, 2]])
        touchdown = np.zeros(self.n, dtype=bool)
        crashed = np.zeros(self.n, dtype=bool)
        beta_att = 1.0 - math.exp(-h / ATTITUDE_TAU_S)
        beta_mot = 1.0 - math.exp(-h / MOTOR_TAU_S)
        for _ in range(subs):
            self.t += h
            air = self.airborne
            active = air & self.motors
            falling = air & ~self.motors
            est = self.pos + self.gps_err
            ref = self.ref
            if active.any():
                ref.update(h, self.t, self.lim, est, self.vel, active)
                drag_target = ref.kind != PATH
                lean, thrust = self.ctl.update(
                    h, self.lim, ref.pos, ref.vel, ref.acc, est, self.vel, self.accel_z,
                    drag_target,
                )  # fmt: skip
                self.lean_acc += beta_att * (lean - self.lean_acc)
                self.thrust += beta_mot * (thrust - self.thrust)
            idle = ~active
            self.lean_acc[idle] = 0.0
            self.thrust[idle] = np.where(falling[idle], -GRAVITY, 0.0)
            va = self.vel - wind3
            speed = np.sqrt(np.einsum("ij,ij->i", va, va))
            acc = -(DRAG_LINEAR + DRAG_QUAD * speed)[:, None] * va
            acc[:, :2] += self.lean_acc
            acc[:, 2] += self.thrust
            acc[~air] = 0.0
            self.vel += acc * h
            self.vel[~air] = 0.0
            self.pos += self.vel * h
            self.accel_z = acc[:, 2]
            td, cr = self._ground(falling)
            touchdown |= td
            crashed |= cr

        speed_h = np.hypot(self.vel[:, 0], self.vel[:, 1])
        turning = speed_h > 0.3
        self.yaw[turning] = np.arctan2(self.vel[turning, 1], self.vel[turning, 0])
        arrived = self._arrivals()
        return StepEvents(
            arrived=np.flatnonzero(arrived),
            touchdown=np.flatnonzero(touchdown),
            crashed=np.flatnonzero(crashed),
        )

    def _ground(self, falling: BoolArr) -> tuple[BoolArr, BoolArr]:
        """Ground contact: touchdown (or crash without thrust); a climbing vehicle is held up."""
        pos, vel, ref = self.pos, self.vel, self.ref
        to_ground = ((ref.kind == PATH) | (ref.kind == POS)) & (ref.dest[:, 2] <= 0.05)
        contact = self.airborne & ((pos[:, 2] <= 0.0) | (to_ground & (pos[:, 2] < 0.05)))
        if not contact.any():
            return contact, contact
        going_down = (ref.kind == LAND) | to_ground | (vel[:, 2] < -0.3)
        speed_h = np.hypot(vel[:, 0], vel[:, 1])
        ground = contact & (falling | (going_down & ((vel[:, 2] < 0) | (speed_h < 0.5))))
        hold_up = contact & ~ground
        pos[contact, 2] = 0.0
        vel[hold_up, 2] = np.maximum(vel[hold_up, 2], 0.0)
        if ground.any():
            vel[ground] = 0.0
            self.airborne[ground] = False
            self.landing[ground] = False
            self.watch[ground] = False
            self._settle(ground)
            rows = np.flatnonzero(ground)
            for i in rows.tolist():
                ref.start_path(i, pos[i].copy(), pos[i].copy(), self.lim)
        return ground & ~falling, ground & falling

    def _arrivals(self) -> BoolArr:
        watching: BoolArr = self.watch & self.airborne & (self.ref.kind == PATH)
        if not watching.any():
            return watching
        d = self.ref.dest - (self.pos + self.gps_err)
        dist = np.where(self.vertical, np.abs(d[:, 2]), np.sqrt(np.einsum("ij,ij->i", d, d)))
        arrived: BoolArr = watching & (dist < self.radius)
        self.watch[arrived] = False
        return arrived

    def lean_angles(self, i: int) -> tuple[float, float]:
        """Roll and pitch (rad) that produce the current horizontal thrust acceleration."""
        an, ae = (float(x) for x in self.lean_acc[i])
        y = float(self.yaw[i])
        fwd = an * math.cos(y) + ae * math.sin(y)
        right = -an * math.sin(y) + ae * math.cos(y)
        return math.atan2(right, GRAVITY), -math.atan2(fwd, GRAVITY)
