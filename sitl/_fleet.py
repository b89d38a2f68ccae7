"""All vehicles' numeric state in arrays, and the vectorised step that produces events.

The per-vehicle Python objects (:class:`sitl._vehicle.Vehicle`) keep the discrete state (mode,
mission, protocol) and only run when something happens to them: the step here finds those
vehicles with array operations, so a thousand idle vehicles cost almost nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl._battery import Batteries
from sitl._config import VehicleConfig, startup_times
from sitl._physics import BoolArr, FloatArr, IntArr, Kinematics


@dataclass(frozen=True, slots=True)
class FleetEvents:
    arrived: IntArr
    touchdown: IntArr
    crashed: IntArr
    battery_empty: IntArr
    gps_fix: IntArr
    ekf_origin: IntArr
    ekf_ready: IntArr
    prearm_report: IntArr
    timer: IntArr
    auto_disarm: IntArr


_EMPTY: IntArr = np.zeros(0, dtype=np.intp)
PREARM_REPORT_S = 30.0  #: ArduPilot reports failing pre-arm checks every 30 s (disarmed)


class Fleet:
    """Arrays for ``len(configs)`` vehicles: kinematics, batteries and status flags."""

    def __init__(self, configs: list[VehicleConfig], seed: int = 0) -> None:
        n = len(configs)
        self.n = n
        self.kin = Kinematics(n, seed)
        self.batt = Batteries(n)
        self.lat0: FloatArr = np.array([c.home[0] for c in configs], dtype=float)
        self.lon0: FloatArr = np.array([c.home[1] for c in configs], dtype=float)
        self.alt0: FloatArr = np.array([c.home[2] for c in configs], dtype=float)
        self.alive: BoolArr = np.ones(n, dtype=bool)
        self.armed: BoolArr = np.zeros(n, dtype=bool)
        self.boot_time: FloatArr = np.zeros(n)
        startup = np.array([startup_times(c) for c in configs], dtype=float).reshape(n, 3)
        self.fix_delay: FloatArr = startup[:, 0].copy()
        self.origin_delay: FloatArr = startup[:, 1].copy()
        self.ekf_delay: FloatArr = startup[:, 2].copy()
        self.has_fix: BoolArr = np.zeros(n, dtype=bool)
        self.ekf_origin: BoolArr = np.zeros(n, dtype=bool)  #: EKF origin and home set
        self.ekf_ready: BoolArr = np.zeros(n, dtype=bool)  #: EKF uses GPS (position ok)
        self.next_prearm: FloatArr = np.full(n, PREARM_REPORT_S)
        self.timer_at: FloatArr = np.full(n, math.inf)
        self.landed_since: FloatArr = np.zeros(n)
        self.disarm_delay: FloatArr = np.full(n, 10.0)
        for i, c in enumerate(configs):
            self.configure(i, c)

    def configure(self, i: int, c: VehicleConfig) -> None:
        k = self.kin
        k.vh[i], k.vup[i], k.vdn[i], k.acc[i] = c.speed_h, c.speed_up, c.speed_dn, c.accel
        self.set_wind(i, c.wind_speed, c.wind_dir, c.wind_gust)
        k.gps_sigma[i] = c.gps_noise_m
        k.seed_vehicle(i, c.seed)
        self.batt.configure(
            i,
            capacity_wh=c.battery_wh,
            cells=c.battery_cells,
            p_hover=c.power_hover_w,
            p_cruise=c.power_cruise_w,
            p_climb=c.power_climb_w,
            v_cruise=c.speed_h,
            v_climb=c.speed_up,
        )

    def set_wind(self, i: int, speed: float, from_deg: float, gust: float) -> None:
        to = math.radians(from_deg) + math.pi  # wind blows *from* from_deg
        self.kin.wind[i] = (speed * math.cos(to), speed * math.sin(to))
        self.kin.gust_sigma[i] = gust

    def boot(self, i: int, t: float) -> None:
        """Vehicle ``i`` (re)boots at ``t``: no GPS fix, no EKF, pre-arm reports from scratch."""
        self.boot_time[i] = t
        self.has_fix[i] = self.ekf_origin[i] = self.ekf_ready[i] = False
        self.next_prearm[i] = t + PREARM_REPORT_S

    def _reached(self, flag: BoolArr, due: BoolArr) -> IntArr:
        """Vehicles (alive) whose start-up stage ``flag`` is due now; the flag is set."""
        rows = np.flatnonzero(~flag & due & self.alive)
        if rows.size:
            flag[rows] = True
        return rows

    def step(self, dt: float, t: float) -> FleetEvents:
        """Advance physics and batteries by ``dt``; ``t`` is the simulated time after it."""
        k, b = self.kin, self.batt
        k.motors &= self.armed & ~b.failed & (b.energy_wh > 0)
        ev = k.step(dt)
        empty = b.step(
            dt, airborne=k.airborne, motors=k.motors, powered=self.alive, vel=k.vel, wind=k.wind
        )
        since_boot = t - self.boot_time
        fix = self._reached(self.has_fix, since_boot >= self.fix_delay)
        origin = self._reached(self.ekf_origin, since_boot >= self.origin_delay)
        ready = self._reached(self.ekf_ready, since_boot >= self.ekf_delay)
        prearm = np.flatnonzero(self.alive & ~self.armed & (t >= self.next_prearm))
        if prearm.size:
            self.next_prearm[prearm] = t + PREARM_REPORT_S
        timer = np.flatnonzero(self.timer_at <= t)
        if timer.size:
            self.timer_at[timer] = math.inf
        if ev.touchdown.size or ev.crashed.size:
            self.landed_since[ev.touchdown] = t
            self.landed_since[ev.crashed] = t
        idle = self.armed & ~k.airborne & (t - self.landed_since >= self.disarm_delay)
        disarm = np.flatnonzero(idle & (self.disarm_delay > 0)) if idle.any() else _EMPTY
        return FleetEvents(
            arrived=ev.arrived,
            touchdown=ev.touchdown,
            crashed=ev.crashed,
            battery_empty=empty,
            gps_fix=fix,
            ekf_origin=origin,
            ekf_ready=ready,
            prearm_report=prearm,
            timer=timer,
            auto_disarm=disarm,
        )
