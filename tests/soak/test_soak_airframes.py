"""The soak's airframes are the ones the recharge advisor plans for."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ocu.soak.harness import Soak, SoakOptions
from sitl._battery import Batteries
from sitl._config import VehicleConfig

SOAK20 = Path(__file__).resolve().parents[2] / "configs" / "soak20.toml"


def test_the_soaks_airframes_draw_the_profiles_power(tmp_path: Path) -> None:
    """The advisor prices a round at ``[mission.airframe]``'s power: level power throughout,
    the climb's while climbing. The soak's stand-in vehicles drew sitl's defaults instead
    (180 W hovering and descending, 220 W at 10 m/s): the rounds its agents measured cost 0.82
    of the advisor's, and every rotation figure was flown on airframes more frugal than the
    ones advised for."""
    soak = Soak(SoakOptions(mission_path=SOAK20, workdir=tmp_path, spares=3, seed=20))
    m = soak.mission
    plan_speed, climb = m.cruise_speed_mps, m.climb_speed_mps
    for g, ov in enumerate(soak.vehicle_overrides()):
        c = VehicleConfig(sysid=g + 1, home=(40.0, -74.0, 0.0), **ov)  # type: ignore[arg-type]
        b = Batteries(1)
        b.configure(
            0, capacity_wh=c.battery_wh, cells=c.battery_cells, p_hover=c.power_hover_w,
            p_cruise=c.power_cruise_w, p_climb=c.power_climb_w, v_cruise=c.speed_h,
            v_climb=c.speed_up,
        )  # fmt: skip

        def draws(vel: tuple[float, float, float], b: Batteries = b) -> float:
            b.step(
                1.0, airborne=np.array([True]), motors=np.array([True]),
                powered=np.array([True]), vel=np.array([vel]), wind=np.zeros((1, 2)),
            )  # fmt: skip
            return float(b.power_w[0])

        level = m.airframe.power_w
        assert draws((plan_speed, 0.0, 0.0)) == pytest.approx(level, rel=0.02)
        assert draws((0.0, 0.0, -m.descent_speed_mps)) == pytest.approx(level, rel=0.02)
        up = draws((0.0, 0.0, climb))  # (its climb limit is drawn up to 15 % above the plan's)
        assert level < up <= m.airframe.climb_power_w + 1e-9
        assert up >= level + (m.airframe.climb_power_w - level) / 1.15 - 1e-6
