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
from sitl._config import VehicleConfig
from sitl._physics import BoolArr, FloatArr, IntArr, Kinematics


@dataclass(frozen=True, slots=True)
class FleetEvents:
    arrived: IntArr
    touchdown: IntArr
    crashed: IntArr
    battery_empty: IntArr
    gps_fix: IntArr
    timer: IntArr
    auto_disarm: IntArr


_EMPTY: IntArr = np.zeros(0, dtype=np.intp)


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
        self.fix_delay: FloatArr = np.array([c.gps_fix_delay for c in configs], dtype=float)
        self.has_fix: BoolArr = np.zeros(n, dtype=bool)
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

    def step(self, dt: float, t: float) -> FleetEvents:
        """Advance physics and batteries by ``dt``; ``t`` is the simulated time after it."""
        k, b = self.kin, self.batt
        k.motors &= self.armed & ~b.failed & (b.energy_wh > 0)
        ev = k.step(dt)
        empty = b.step(
            dt, airborne=k.airborne, motors=k.motors, powered=self.alive, vel=k.vel, wind=k.wind
        )
        since_boot = t - self.boot_time
        fix = np.flatnonzero(~self.has_fix & (since_boot >= self.fix_delay) & self.alive)
        if fix.size:
            self.has_fix[fix] = True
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
            timer=timer,
            auto_disarm=disarm,
        )
