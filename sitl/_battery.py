"""Battery model for every vehicle at once: energy, power draw, voltage, current, faults.

Power while flying is the hover power plus a share of the cruise surplus that grows with
airspeed (ground velocity minus wind) and a share of the climb surplus that grows with climb
rate. Armed on the ground the motors idle; disarmed only the avionics draw. Voltage follows a
simple open-circuit curve per cell minus an internal-resistance sag.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from sitl._physics import BoolArr, FloatArr

CELL_FULL_V = 4.2
CELL_EMPTY_V = 3.3
CELL_NOMINAL_V = 3.7
AVIONICS_W = 3.0
IDLE_FRACTION = 0.12
R_INTERNAL_PER_CELL = 0.005  # ohm


class Batteries:
    """State of ``n`` batteries. Energies in Wh, powers in W."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.capacity_wh: FloatArr = np.full(n, 80.0)
        self.energy_wh: FloatArr = np.full(n, 80.0)
        self.consumed_mah: FloatArr = np.zeros(n)
        self.cells: FloatArr = np.full(n, 4.0)
        self.p_hover: FloatArr = np.full(n, 180.0)
        self.p_cruise: FloatArr = np.full(n, 220.0)
        self.p_climb: FloatArr = np.full(n, 300.0)
        self.v_cruise: FloatArr = np.full(n, 10.0)
        self.v_climb: FloatArr = np.full(n, 2.5)
        self.drain_factor: FloatArr = np.ones(n)
        self.failed: BoolArr = np.zeros(n, dtype=bool)
        #: Wh per second flowing in while on a charger (0: off it); arming takes it off
        self.charge_wh_s: FloatArr = np.zeros(n)
        self.power_w: FloatArr = np.zeros(n)
        self.current_a: FloatArr = np.zeros(n)

    def configure(
        self,
        i: int,
        *,
        capacity_wh: float,
        cells: int,
        p_hover: float,
        p_cruise: float,
        p_climb: float,
        v_cruise: float,
        v_climb: float,
    ) -> None:
        self.capacity_wh[i] = capacity_wh
        self.energy_wh[i] = capacity_wh
        self.consumed_mah[i] = 0.0
        self.cells[i] = cells
        self.p_hover[i] = p_hover
        self.p_cruise[i] = max(p_cruise, p_hover)
        self.p_climb[i] = max(p_climb, p_hover)
        self.v_cruise[i] = v_cruise
        self.v_climb[i] = v_climb

    def capacity_mah(self, i: int) -> float:
        return float(self.capacity_wh[i] / (self.cells[i] * CELL_NOMINAL_V) * 1000.0)

    def step(
        self,
        dt: float,
        *,
        airborne: BoolArr,
        motors: BoolArr,
        powered: BoolArr,
        vel: FloatArr,
        wind: FloatArr,
    ) -> npt.NDArray[np.intp]:
        """Draw ``dt`` seconds of power; return the vehicles whose battery just ran empty."""
        air_h = np.hypot(vel[:, 0] - wind[:, 0], vel[:, 1] - wind[:, 1])
        cruise = (self.p_cruise - self.p_hover) * np.minimum(air_h / self.v_cruise, 2.0) ** 2
        climb = (self.p_climb - self.p_hover) * np.clip(vel[:, 2] / self.v_climb, 0.0, 2.0)
        flying = airborne & motors
        power = np.where(flying, self.p_hover + cruise + climb, 0.0)
        power = np.where(motors & ~airborne, IDLE_FRACTION * self.p_hover, power)
        power = np.where(powered & ~motors, AVIONICS_W, power)
        power *= self.drain_factor
        had = self.energy_wh > 0
        self.energy_wh = np.maximum(self.energy_wh - power * dt / 3600.0, 0.0)
        if self.charge_wh_s.any():
            self._charge(dt, motors)
        volts = self.voltage_array()
        self.current_a = np.where(powered, power / np.maximum(volts, 1.0), 0.0)
        self.consumed_mah += self.current_a * dt / 3.6
        self.power_w = power
        return np.flatnonzero(had & (self.energy_wh <= 0))

    def soc(self) -> FloatArr:
        """State of charge 0..1 (0 when failed)."""
        s = self.energy_wh / np.maximum(self.capacity_wh, 1e-9)
        return np.where(self.failed, 0.0, s)

    def voltage_array(self) -> FloatArr:
        soc = self.soc()
        cell = CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * np.sqrt(np.clip(soc, 0.0, 1.0))
        sag = self.current_a * R_INTERNAL_PER_CELL * self.cells
        v = self.cells * cell - sag
        return np.where(self.failed, self.cells * 2.5, v)

    def soc_of(self, i: int) -> float:
        if self.failed[i]:
            return 0.0
        return float(self.energy_wh[i] / max(float(self.capacity_wh[i]), 1e-9))

    def voltage_of(self, i: int) -> float:
        cells = float(self.cells[i])
        if self.failed[i]:
            return cells * 2.5
        cell = (
            CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * min(max(self.soc_of(i), 0.0), 1.0) ** 0.5
        )
        return float(cells * cell - float(self.current_a[i]) * R_INTERNAL_PER_CELL * cells)

    def empty(self, i: int) -> bool:
        return bool(self.failed[i] or self.energy_wh[i] <= 0.0)

    def recharge(self, i: int, seconds: float = 0.0) -> None:
        """A full battery at once (``seconds`` 0: a battery swap), or charged from where it is
        at the rate that fills an empty one in ``seconds`` (a charger), until full or armed."""
        self.failed[i] = False
        if seconds <= 0.0:
            self.energy_wh[i] = self.capacity_wh[i]
            self.consumed_mah[i] = 0.0
            self.charge_wh_s[i] = 0.0
        else:
            self.charge_wh_s[i] = self.capacity_wh[i] / seconds

    def charging(self, i: int) -> bool:
        return bool(self.charge_wh_s[i] > 0.0)

    def _charge(self, dt: float, motors: BoolArr) -> None:
        on = (self.charge_wh_s > 0.0) & ~motors & ~self.failed
        self.charge_wh_s[~on] = 0.0
        filled = np.minimum(self.energy_wh + self.charge_wh_s * dt, self.capacity_wh)
        gained = np.where(on, filled - self.energy_wh, 0.0)
        # the charge counter falls in proportion to the energy put back, so it reads 0 (100 %)
        # exactly when the pack is full (charge drawn at a voltage above nominal is less than
        # energy / nominal volts: taking that back would read full early)
        deficit = self.capacity_wh - self.energy_wh
        left = np.where(deficit > 0.0, (deficit - gained) / np.maximum(deficit, 1e-12), 0.0)
        self.energy_wh += gained
        self.consumed_mah = np.where(
            on, self.consumed_mah * np.clip(left, 0.0, 1.0), self.consumed_mah
        )
