"""Leg times: the plan times each leg as the agent's reference flies it, ramps included."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_rules import Track, TrackLimits
from firmware_rules._geo import Position, offset
from ocu.config import MissionConfig, load_mission
from ocu.planning.timing import leg_seconds
from tests.ocu.conftest import BASE

ORIGIN = Position(40.0, -74.0, 20.0)


def _config(**kw: float) -> MissionConfig:
    return load_mission(None, {**BASE, **kw})


@settings(max_examples=60, deadline=None)
@given(
    north=st.floats(-400, 400), east=st.floats(-400, 400), up=st.floats(-95, 95),
    cruise=st.floats(2.0, 15.0), climb=st.floats(0.5, 5.0), descent=st.floats(0.5, 4.0),
    accel=st.floats(0.5, 5.0), jerk=st.floats(1.0, 20.0),
)  # fmt: skip
def test_leg_time_is_the_agents_reference_time(
    north: float, east: float, up: float, cruise: float, climb: float,
    descent: float, accel: float, jerk: float,
) -> None:  # fmt: skip
    """The plan's leg time is what the agent's Track takes on the same leg and limits: the
    schedule's phases are only right if the two agree."""
    cfg = _config(
        cruise_speed_mps=cruise, climb_speed_mps=climb, descent_speed_mps=descent,
        accel_mps2=accel, jerk_mps3=jerk,
    )  # fmt: skip
    end = offset(ORIGIN, north=north, east=east, up=up)
    limits = TrackLimits(speed_h=cruise, speed_up=climb, speed_dn=descent, accel=accel, jerk=jerk)
    track = Track(ORIGIN, end, limits)
    d = np.array([north, east, up])
    planned = float(leg_seconds(np.zeros(3), d, cfg))
    assert planned == pytest.approx(track.duration(), rel=1e-4, abs=1e-6)


def test_ramps_add_to_length_over_speed() -> None:
    """A long leg takes its length over its speed plus a speeding up and a braking that
    shrink as the limits grow; a leg too short to reach its speed takes longer still per metre."""
    cfg = _config(cruise_speed_mps=8.0, climb_speed_mps=2.5, descent_speed_mps=1.5)
    leg = np.array([400.0, 0.0, 0.0])
    soft = float(leg_seconds(np.zeros(3), leg, cfg))
    hard = float(
        leg_seconds(np.zeros(3), leg, cfg.model_copy(update={"accel_mps2": 5.0, "jerk_mps3": 20.0}))
    )
    assert 400.0 / 8.0 < hard < soft
    # 0 -> 8 m/s and back at 2.5 m/s/s and 1 m/s/s/s: several seconds each way
    assert 4.0 < soft - 50.0 < 12.0
    short = float(leg_seconds(np.zeros(3), np.array([4.0, 0.0, 0.0]), cfg))
    assert short / 4.0 > soft / 400.0


def test_many_legs_at_once_match_one_at_a_time() -> None:
    cfg = _config()
    rng = np.random.default_rng(3)
    p0 = rng.uniform(-300, 300, (50, 3))
    p1 = rng.uniform(-300, 300, (50, 3))
    p1[7] = p0[7]  # a leg of no length takes no time
    together = leg_seconds(p0, p1, cfg)
    assert together.shape == (50,)
    assert together[7] == 0.0
    for i in range(50):
        assert together[i] == pytest.approx(float(leg_seconds(p0[i], p1[i], cfg)))
