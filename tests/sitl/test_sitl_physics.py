"""The stand-in's flight physics and position controller (sitl._physics), in simulated time.

Each test drives :class:`~sitl._physics.Kinematics` step by step (20 Hz, as the swarm does)
and checks a behaviour that would vanish if the model broke: the path starts at the stopping
point, a posvel target is advanced and then times out, wind is a force the integrator must
learn, turbulence and GPS noise move the airframe, landing holds its position.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl._physics import Kinematics
from sitl._poscontrol import GRAVITY, stopping_distance

DT = 0.05


def _flying(n: int = 1, up: float = 30.0, seed: int = 0) -> Kinematics:
    k = Kinematics(n, seed=seed)
    k.pos[:] = (0.0, 0.0, up)
    k.airborne[:] = k.motors[:] = True
    for i in range(n):
        k.hold(i)
    return k


def _run(k: Kinematics, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        k.step(DT)


def _cross(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance of point ``p`` from the line through ``a`` and ``b``."""
    u = (b - a) / np.linalg.norm(b - a)
    r = p - a
    return float(np.linalg.norm(r - np.dot(r, u) * u))


def _cruise_north(k: Kinematics, seconds: float = 40.0) -> None:
    """Fly a long leg north until at cruise speed (WPNAV_SPEED 8 m/s)."""
    k.vh[0] = 8.0
    k.fly_to(0, 3000.0, 0.0, 30.0)
    _run(k, seconds)


@settings(max_examples=12, deadline=None)
@given(
    n=st.floats(-150, 150),
    e=st.floats(-150, 150),
    u=st.floats(5, 60),
    vh=st.floats(2, 12),
    vup=st.floats(0.5, 5),
    vdn=st.floats(0.5, 3),
)
def test_leg_reference_respects_every_limit_and_is_tracked(
    n: float, e: float, u: float, vh: float, vup: float, vdn: float
) -> None:
    k = _flying()
    k.vh[0], k.vup[0], k.vdn[0] = vh, vup, vdn
    k.fly_to(0, n, e, u, radius=0.2)
    start, goal = k.leg_start[0].copy(), np.array([n, e, u])
    long_leg = np.linalg.norm(goal - start) > 1.0
    prev_v, prev_a = np.zeros(3), np.zeros(3)
    worst_cross = worst_speed = 0.0
    steps = round((float(k.ref.prof.end[0]) + 15.0) / DT)
    for _ in range(steps):
        ev = k.step(DT)
        rv, ra = k.ref.vel[0], k.ref.acc[0]
        # the reference: on the straight line, within the speed, accel and jerk limits
        assert math.hypot(rv[0], rv[1]) <= vh + 1e-9
        assert -vdn - 1e-9 <= rv[2] <= vup + 1e-9
        assert math.hypot(ra[0], ra[1]) <= 2.5 + 1e-6  # WPNAV_ACCEL
        assert abs(ra[2]) <= 1.0 + 1e-6  # WPNAV_ACCEL_Z
        assert np.linalg.norm(ra - prev_a) <= 1.0 * DT + 1e-6  # WPNAV_JERK 1 m/s³
        assert np.linalg.norm(rv - prev_v) <= 2.7 * DT + 1e-6
        prev_v, prev_a = rv.copy(), ra.copy()
        if long_leg:
            assert _cross(k.ref.pos[0], start, goal) < 1e-6
            worst_cross = max(worst_cross, _cross(k.pos[0], start, goal))
        worst_speed = max(worst_speed, math.hypot(k.vel[0, 0], k.vel[0, 1]))
        if ev.arrived.size:
            break
    else:
        pytest.fail("never arrived within 0.2 m")
    # the airframe: close to the line in calm air, a little over the speed while catching up
    assert worst_cross < 0.3
    assert worst_speed <= vh * 1.05 + 0.05
    assert np.linalg.norm(k.pos[0] - goal) < 0.2


@pytest.mark.parametrize("guided", [True, False], ids=["guided-position", "waypoint-leg"])
def test_a_position_target_starts_its_path_at_the_stopping_point(guided: bool) -> None:
    k = _flying()
    _cruise_north(k)
    here, v = k.pos[0].copy(), k.vel[0].copy()
    assert v[0] == pytest.approx(8.0, abs=0.1)
    goal = np.array([here[0], 300.0, 30.0])  # 300 m east of here
    k.goto(0, *goal) if guided else k.fly_to(0, *goal)
    d = float(stopping_distance(8.0, 1.0, 2.5))  # 1.25 + 8²/5 = 14.05 m
    expect = here + v * (d / np.linalg.norm(v))
    start = k.ref.pos[0].copy()  # where the controller's target starts
    assert np.allclose(start[:2], expect[:2], atol=0.05)
    from_here, from_stop = [], []
    for _ in range(round(50 / DT)):
        k.step(DT)
        from_here.append(_cross(k.pos[0], here, goal))
        from_stop.append(_cross(k.pos[0], start, goal))
    # it flies the line from the stopping point, not the one from where it was commanded
    assert max(from_here[200:500]) > 5.0
    assert max(from_stop[300:]) < 0.2
    assert np.linalg.norm(k.pos[0] - goal) < 0.3


def test_guided_position_control_shapes_horizontal_and_vertical_apart() -> None:
    """ArduCopter's GUIDED position control (input_pos_xyz) shapes north/east and up with
    different jerk/accel limits and re-aims at the target every step: a climbing leg bows
    out and the error decays as it nears the target (seen on real ArduCopter 4.5.5 SITL,
    about 1.4 m on the bench legs). A waypoint leg (S-curve along the line) does not."""

    def climb(guided: bool) -> list[float]:
        k = _flying()
        start, goal = k.pos[0].copy(), np.array([270.0, 0.0, 110.0])
        k.goto(0, *goal) if guided else k.fly_to(0, *goal)
        cross = []
        for _ in range(round(60 / DT)):
            k.step(DT)
            cross.append(_cross(k.pos[0], start, goal))
        return cross

    shaped, leg = climb(True), climb(False)
    assert max(shaped) > 0.5
    peak = int(np.argmax(shaped))
    assert shaped[peak + 200] < 0.75 * shaped[peak]  # decays towards the target
    assert max(leg) < 0.3


def test_posvel_target_is_advanced_tracked_and_times_out() -> None:
    k = _flying()
    k.guid_timeout[0] = 3.0
    v = np.array([0.0, 5.0, 0.5])  # east at 5 m/s, climbing 0.5 m/s
    p0 = k.pos[0].copy()
    errors = []
    t = 0.0
    for step in range(round(30 / DT)):
        if step % 2 == 0:  # a message every 0.1 s
            k.fly_posvel(0, p0 + v * t, v)
        k.step(DT)
        t += DT
        if t > 10:
            errors.append(np.linalg.norm(k.pos[0] - (p0 + v * t)))
    assert max(errors) < 0.3  # tracked, once the start-up transient is over
    last = p0 + v * (t - DT)  # the last message
    _run(k, 2.0)
    assert k.vel[0, 1] == pytest.approx(5.0, abs=0.3)  # still advancing at the given speed
    _run(k, 15.0)
    assert np.linalg.norm(k.vel[0]) < 0.05  # stopped after GUID_TIMEOUT ...
    held = last + v * 3.0  # ... holding the target as it stood then
    assert np.linalg.norm(k.pos[0] - held) < 0.3


def test_posvelaccel_target_changes_its_velocity_between_messages() -> None:
    """ArduCopter's set_destination_posvelaccel: between two messages the target's velocity
    changes at the given acceleration (and the position with it), so a braking reference sent
    at 5 Hz is followed without overrunning its end; without the acceleration the target
    coasts on at the last velocity."""
    for with_acc in (True, False):
        k = _flying()
        p0 = k.pos[0].copy()
        a = np.array([0.0, -1.0, 0.0])  # braking eastwards at 1 m/s²
        v = np.array([0.0, 5.0, 0.0])
        k.fly_posvel(0, p0, v, a if with_acc else None)
        _run(k, 1.0)  # no message for 1 s
        want_v = v + (a if with_acc else 0.0) * 1.0
        assert np.allclose(k.ref.in_vel[0], want_v, atol=1e-6)
        want_p = p0 + v * 1.0 + ((a * 0.5) if with_acc else 0.0)
        assert np.linalg.norm(k.ref.in_pos[0] - want_p) < 0.06  # one step of rounding


def test_steady_crosswind_is_a_transient_the_integrator_removes() -> None:
    k = _flying()
    _cruise_north(k)
    assert abs(k.pos[0, 1]) < 0.01  # calm: on the line
    k.wind[0] = (0.0, -5.0)  # 5 m/s from the east
    east = []
    for _ in range(round(30 / DT)):
        k.step(DT)
        east.append(float(k.pos[0, 1]))
    peak = max(abs(x) for x in east)
    assert 0.2 < peak < 2.0  # the wind pushes it off the line ...
    assert min(east) < -0.2  # ... downwind (west)
    assert max(abs(x) for x in east[-100:]) < 0.02  # and the integrator learned the force
    drag_force = k.ctl.i_xy[0, 1]
    assert drag_force > 0.5  # it now leans into the wind (east) to hold the line


def test_a_new_target_keeps_the_learned_wind_force() -> None:
    """A new leg starts from the current lean (AC_PosControl init_xy_controller puts the
    current acceleration in the integrator): a crosswind learned on the last leg stays
    learned. (Re-targeting straight ahead still brakes to the stopping point and speeds up
    again, which changes the drag a little.)"""
    k = _flying()
    k.wind[0] = (0.0, -5.0)
    _cruise_north(k, 60.0)
    assert abs(k.pos[0, 1]) < 0.01
    k.fly_to(0, float(k.pos[0, 0]) + 2000.0, 0.0, 30.0)
    east = []
    for _ in range(round(40 / DT)):
        k.step(DT)
        east.append(abs(float(k.pos[0, 1])))
    assert max(east) < 0.15  # forgetting the wind would cost half a metre


def test_turbulence_moves_the_airframe_and_is_seeded() -> None:
    def cruise(sigma: float, seed: int) -> np.ndarray:
        k = _flying(seed=seed)
        k.gust_sigma[0] = sigma
        _cruise_north(k, 20.0)
        track = []
        for _ in range(round(60 / DT)):
            k.step(DT)
            track.append(k.pos[0].copy())
        return np.array(track)

    calm, rough = cruise(0.0, 1), cruise(1.0, 1)
    assert np.abs(calm[:, 1]).max() < 0.01
    rms = float(np.sqrt(np.mean(rough[:, 1] ** 2)))
    assert 0.03 < rms < 1.0  # a real, bounded cross-track error
    assert np.array_equal(rough, cruise(1.0, 1))  # the same seed flies the same
    assert not np.array_equal(rough, cruise(1.0, 2))


def test_turbulence_is_per_vehicle_seeded() -> None:
    a = Kinematics(3)
    b = Kinematics(1)
    a.seed_vehicle(2, 77)
    b.seed_vehicle(0, 77)
    for k in (a, b):
        k.airborne[:] = k.motors[:] = True
        k.pos[:, 2] = 30.0
        k.gust_sigma[:] = 1.0
        for i in range(k.n):
            k.hold(i)
        _run(k, 10.0)
    assert np.array_equal(a.pos[2], b.pos[0])  # its own seed alone, wherever it sits


def test_gps_noise_moves_the_airframe_not_the_estimate() -> None:
    k = _flying(seed=3)
    k.gps_sigma[0] = 1.0
    hold = k.target[0].copy()
    truth, est = [], []
    for _ in range(round(120 / DT)):
        k.step(DT)
        truth.append(np.linalg.norm(k.pos[0, :2] - hold[:2]))
        est.append(np.linalg.norm(k.estimate(0)[:2] - hold[:2]))
    assert np.allclose(k.estimate(0), k.pos[0] + k.gps_err[0])
    rms_truth = float(np.sqrt(np.mean(np.square(truth))))
    rms_est = float(np.sqrt(np.mean(np.square(est))))
    assert rms_truth > 0.5  # it really flies to a wrong place ...
    assert rms_est < 0.4 * rms_truth  # ... while its estimate stays near the target


def test_cruise_lean_is_plausible() -> None:
    k = _flying()
    k.vh[0] = 10.0
    k.fly_to(0, 3000.0, 0.0, 30.0)
    _run(k, 60.0)
    assert k.vel[0, 0] == pytest.approx(10.0, abs=0.05)
    lean = math.degrees(math.atan(np.linalg.norm(k.lean_acc[0]) / GRAVITY))
    assert 15.0 < lean < 25.0  # drag on the airspeed needs a lean, as on a real quad
    roll, pitch = k.lean_angles(0)
    assert math.degrees(-pitch) == pytest.approx(lean, abs=0.5) and abs(roll) < 0.01


def test_land_touchdown_and_fall() -> None:
    k = Kinematics(2)
    k.pos[:] = (0.0, 0.0, 20.0)
    k.airborne[:] = True
    k.motors[:] = (True, False)  # vehicle 1 has no thrust
    k.land(0)
    touchdown = crashed = None
    for step in range(1200):
        ev = k.step(DT)
        if ev.touchdown.size and touchdown is None:
            touchdown = step * DT
        if ev.crashed.size and crashed is None:
            crashed = step * DT
    # LAND: 10 m at WPNAV_SPEED_DN 1.5 m/s, then 10 m at LAND_SPEED 0.5 m/s
    assert touchdown == pytest.approx(10 / 1.5 + 10 / 0.5, rel=0.08)
    assert crashed is not None and crashed < 2.5  # a fall from 20 m (with drag)
    assert not k.airborne.any() and (k.pos[:, 2] == 0).all()


def test_land_holds_its_position_in_a_crosswind() -> None:
    k = _flying(up=15.0)
    spot = k.estimate(0)[:2].copy()
    k.land(0)
    k.wind[0] = (3.0, -4.0)  # a 5 m/s wind gets up as it starts down
    drift = []
    for _ in range(round(60 / DT)):
        ev = k.step(DT)
        drift.append(float(np.linalg.norm(k.estimate(0)[:2] - spot)))
        if ev.touchdown.size:
            break
    else:
        pytest.fail("never touched down")
    assert max(drift) > 0.1  # pushed ...
    assert drift[-1] < 0.05  # ... and back over the spot by touchdown


def test_wind_estimate_needs_drag_fusion_and_flight() -> None:
    k = _flying(2)
    k.airborne[1] = k.motors[1] = False  # vehicle 1 stays on the ground
    k.wind[:] = (0.0, -5.0)
    _run(k, 40.0)
    assert not k.wind_est.any()  # no drag model: EKF3 estimates no wind
    k.wind_fusion[:] = True
    _run(k, 1.0)
    assert 0.0 < np.linalg.norm(k.wind_est[0]) < 2.0  # an estimate lags
    _run(k, 40.0)
    assert np.allclose(k.wind_est[0], (0.0, -5.0), atol=0.05)
    assert not k.wind_est[1].any()  # drag fusion needs flight
