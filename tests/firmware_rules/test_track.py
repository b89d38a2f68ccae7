"""The reference a drone tracks along its planned leg (firmware_rules._track): it stays on the
planned segment, within the autopilot's limits, waits for a lagging drone, and ends at rest."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_rules._geo import Position, distance_m, north_east, offset
from firmware_rules._track import (
    LAG_SLOW_M,
    LAG_SPAN_M,
    MIN_SPEED,
    Limits,
    Track,
    line_speed,
)

ORIGIN = Position(47.397742, 8.545594, 0.0)
metres = st.floats(-400.0, 400.0, allow_nan=False)
alts = st.floats(5.0, 120.0, allow_nan=False)
limits = st.builds(
    Limits,
    speed_h=st.floats(1.0, 15.0),
    speed_up=st.floats(0.5, 5.0),
    speed_dn=st.floats(0.5, 3.0),
    accel=st.floats(0.5, 4.0),
)


def _leg(n0: float, e0: float, z0: float, n1: float, e1: float, z1: float) -> tuple[Position, ...]:
    a = offset(ORIGIN, north=n0, east=e0, up=z0)
    b = offset(ORIGIN, north=n1, east=e1, up=z1)
    return a, b


@given(n=metres, e=metres, up=st.floats(-100.0, 100.0))
def test_offset_inverts_north_east(n: float, e: float, up: float) -> None:
    p = offset(ORIGIN, north=n, east=e, up=up)
    got_n, got_e = north_east(ORIGIN, p)
    assert math.isclose(got_n, n, abs_tol=1e-3) and math.isclose(got_e, e, abs_tol=1e-3)
    assert math.isclose(p.alt - ORIGIN.alt, up, abs_tol=1e-9)


@settings(max_examples=60, deadline=None)
@given(metres, metres, alts, metres, metres, alts, limits)
def test_a_drone_that_follows_flies_the_planned_line_within_limits(
    n0: float, e0: float, z0: float, n1: float, e1: float, z1: float, lim: Limits
) -> None:
    a, b = _leg(n0, e0, z0, n1, e1, z1)
    track = Track(a, b, lim)
    dt, clock, drone = 0.1, 0.0, a
    bound = track.length / track.cruise + 2 * track.cruise / lim.accel + 60.0
    last_s, last_speed = 0.0, 0.0
    while not track.done:
        sp = track.advance(clock, drone)
        assert track.cross_track(sp.position) < 1e-3  # the reference is on the planned line
        vn, ve, vd = sp.velocity_ned
        assert math.hypot(vn, ve) <= lim.speed_h + 1e-6
        assert -vd <= lim.speed_up + 1e-6 and vd <= lim.speed_dn + 1e-6
        assert track.s >= last_s  # never backwards
        # accelerates no harder than its limit (the floor speed aside)
        assert track.speed - last_speed <= lim.accel * dt + 0.31 + 1e-6
        last_s, last_speed = track.s, track.speed
        drone = sp.position  # a perfect follower
        clock += dt
        assert clock < bound, "the reference never reached the end"
    end = track.advance(clock, drone)
    assert end.velocity_ned == (0.0, 0.0, 0.0)
    assert distance_m(end.position, b) < 1e-3


@settings(max_examples=40, deadline=None)
@given(metres, metres, alts, metres, metres, alts, limits, st.floats(0.0, 0.8))
def test_the_reference_waits_for_a_drone_that_lags(
    n0: float, e0: float, z0: float, n1: float, e1: float, z1: float, lim: Limits, ratio: float
) -> None:
    """A drone held back (a headwind, its climb rate) is never left more than the lag limit
    behind: a reference that ran ahead would pull it off the line along its slow axis."""
    a, b = _leg(n0, e0, z0, n1, e1, z1)
    track = Track(a, b, lim)
    dt, s_drone = 0.1, 0.0
    for step in range(400):
        u = track.unit
        drone = offset(a, north=u[0] * s_drone, east=u[1] * s_drone, up=u[2] * s_drone)
        track.advance(step * dt, drone)
        assert track.s - s_drone <= LAG_SLOW_M + LAG_SPAN_M + track.cruise * dt + 1e-6
        s_drone = min(track.length, s_drone + ratio * track.speed * dt)


def test_a_clock_that_goes_back_does_not_jump_the_reference() -> None:
    a, b = _leg(0, 0, 30, 200, 0, 30)
    track = Track(a, b, Limits(10.0, 2.5, 1.5, 2.5))
    track.advance(100.0, a)
    track.advance(100.1, a)
    s = track.s
    track.advance(3.0, a)  # the autopilot rebooted: its boot clock starts again
    assert track.s == s
    track.advance(50.0, a)  # a long pause in the position stream is not integrated whole
    assert track.s - s <= track.cruise * 1.0


def test_line_speed_takes_the_binding_limit() -> None:
    lim = Limits(speed_h=10.0, speed_up=2.5, speed_dn=1.5, accel=2.5)
    assert line_speed((1.0, 0.0, 0.0), lim) == 10.0
    assert line_speed((0.0, 0.0, 1.0), lim) == 2.5
    assert line_speed((0.0, 0.0, -1.0), lim) == 1.5
    climb = (0.8, 0.0, 0.6)  # 10 m/s along would climb at 6 m/s: the climb rate binds
    assert math.isclose(line_speed(climb, lim), 2.5 / 0.6)


def test_limits_refuse_nonsense() -> None:
    for bad in (0.0, -1.0, math.nan, math.inf):
        try:
            Limits(speed_h=bad)
        except ValueError as exc:
            assert "speed_h" in str(exc)
        else:
            raise AssertionError(f"Limits(speed_h={bad}) was accepted")


@settings(max_examples=60, deadline=None)
@given(metres, metres, alts, metres, metres, alts, limits, st.floats(0.05, 0.95))
def test_braking_rests_on_the_line_within_the_limits(
    n0: float, e0: float, z0: float, n1: float, e1: float, z1: float, lim: Limits, at: float
) -> None:
    """Land-now mid-leg: the reference sheds its speed along the planned line, no faster than
    the limits allow, and rests short of the planned end, on the segment."""
    a, b = _leg(n0, e0, z0, n1, e1, z1)
    track = Track(a, b, lim)
    dt, clock, drone = 0.05, 0.0, a
    while track.s < at * track.length:
        drone = track.advance(clock, None).position
        clock += dt
    v0, s0, planned = track.speed, track.s, track.length
    track.brake()
    assert track.length <= planned + 1e-9
    remaining = planned - s0
    last = track.speed
    steps = 0
    while not track.done:
        sp = track.advance(clock, drone)
        drone = sp.position
        assert track.cross_track(sp.position) < 1e-3  # still on the planned segment
        assert track.speed <= max(last, MIN_SPEED) + 1e-6  # it only slows down ...
        assert last - track.speed <= lim.accel * dt * 1.1 + MIN_SPEED + 1e-6  # ... within limits
        last = track.speed
        clock += dt
        steps += 1
        assert steps < 20_000, "the braking reference never came to rest"
    rest = track.advance(clock, drone)
    assert rest.velocity_ned == (0.0, 0.0, 0.0)
    assert distance_m(rest.position, track.end) < 1e-3
    assert track.progress(track.end) <= planned + 1e-6
    # it rested no later than a stop at the acceleration limit alone would (jerk aside: the
    # square root and cube root limits meet), and short of the planned end when there was room
    shed = (track.length - s0) - max(v0 * v0 / (2 * lim.accel), math.sqrt(v0**3 / lim.jerk))
    assert shed <= 1e-6
    if remaining > 2 * max(v0 * v0 / lim.accel, math.sqrt(v0**3 / lim.jerk)) + 1e-3:
        assert track.length < planned - 1e-3, "it did not brake: it flew on to the planned end"
