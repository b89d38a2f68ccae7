"""Tracking one planned leg: a reference point that moves along the *planned* straight line.

The certificate assumes every drone flies its planned segment, start to end, within the
corridor. Sending the autopilot one position target per leg does not give that: ArduCopter
starts every target's path from its own stopping point, so a leg begun off its start (an
arrival radius away, still moving from the last leg, or after a gust) stays off the planned
line, decaying only towards its end. Instead the agent streams the autopilot a *reference*
on the planned line — position plus velocity feed-forward (SET_POSITION_TARGET_GLOBAL_INT with
a position + velocity type mask, ArduCopter's GUIDED "posvel") — and the autopilot's position
controller tracks it. Measured on real ArduCopter 4.5.5 SITL (5 m/s wind, SIM_WIND_TURB 1):
at most 0.45 m off the planned line mid-leg, against up to 1.7 m (no wind) with one target per leg.

The reference's speed along the line starts at rest at the planned start, accelerates up to
the autopilot's speed limits for the leg's slope (horizontal, climb or descent, whichever
binds), and brakes to rest at the planned end, where the drone turns; acceleration and jerk
stay within the autopilot's own limits (ArduCopter: WPNAV_ACCEL, WPNAV_JERK), because a
reference the autopilot's jerk-limited shaping cannot follow is overshot: on ArduCopter SITL a
trapezoid braking at WPNAV_ACCEL overran a 20 m leg's end by 3.7 m. The setpoint carries the
acceleration too (position + velocity + acceleration), so the autopilot brakes with it.
It is advanced on the *autopilot's* clock (GLOBAL_POSITION_INT ``time_boot_ms``: real
time on a drone, simulated time on a sped-up simulator), and slows down, then waits, while the
drone lags behind it: a reference that runs ahead of a drone held back by a headwind or its
climb rate pulls it off the line along the lagging axis.

Pure: no I/O; the flight (:mod:`firmware_rules._flight`) feeds it positions and sends what it
returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_rules._geo import Position, north_east, offset

#: slowest reference speed (m/s): a reference at rest at the start would never move
MIN_SPEED = 0.3
#: the reference slows once it is this far ahead of the drone along the line (m) ...
LAG_SLOW_M = 0.5
#: ... and stops advancing this much further ahead
LAG_SPAN_M = 1.0
#: a pause in the position stream longer than this (autopilot seconds) is not integrated
MAX_STEP_S = 1.0


@dataclass(frozen=True, slots=True)
class Limits:
    """What the reference may ask of the autopilot (m/s, m/s²)."""

    speed_h: float = 5.0
    speed_up: float = 2.0
    speed_dn: float = 1.0
    accel: float = 1.0
    jerk: float = 1.0

    def __post_init__(self) -> None:
        for name in ("speed_h", "speed_up", "speed_dn", "accel", "jerk"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A reference point on the planned line, its velocity (north, east, down; m/s) and its
    acceleration (m/s²)."""

    position: Position
    velocity_ned: tuple[float, float, float]
    accel_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Track:
    """The reference along the planned leg ``start`` -> ``end`` (altitudes relative to home)."""

    def __init__(self, start: Position, end: Position, limits: Limits) -> None:
        self.start = start
        self.end = end
        n, e = north_east(start, end)
        up = end.alt - start.alt
        self.length = math.sqrt(n * n + e * e + up * up)
        if self.length > 0.0:
            self.unit = (n / self.length, e / self.length, up / self.length)
        else:
            self.unit = (0.0, 0.0, 0.0)
        self.accel = limits.accel
        self.jerk = limits.jerk
        self.cruise = line_speed(self.unit, limits)
        self.s = 0.0  #: along-track distance of the reference from the start (m)
        self.speed = 0.0  #: the reference's speed now (m/s)
        self.rate = 0.0  #: its acceleration along the line now (m/s²)
        self._clock: float | None = None

    @property
    def done(self) -> bool:
        """The reference has reached the planned end (and rests there)."""
        return self.s >= self.length

    def progress(self, p: Position) -> float:
        """Along-track distance of ``p`` from the start (negative: behind it)."""
        n, e = north_east(self.start, p)
        u = self.unit
        return n * u[0] + e * u[1] + (p.alt - self.start.alt) * u[2]

    def cross_track(self, p: Position) -> float:
        """3-D distance of ``p`` from the planned segment."""
        n, e = north_east(self.start, p)
        up = p.alt - self.start.alt
        s = min(max(self.progress(p), 0.0), self.length)
        u = self.unit
        dn, de, du = n - s * u[0], e - s * u[1], up - s * u[2]
        return math.sqrt(dn * dn + de * de + du * du)

    def _reach(self, d: float) -> float:
        """Fastest speed that can still be shed (or built up) within ``d`` metres from rest,
        within the acceleration and jerk limits."""
        d = max(d, 0.0)
        return min(math.sqrt(2.0 * self.accel * d), math.cbrt(self.jerk * d * d))

    def stopping_distance(self, speed: float) -> float:
        """Shortest distance in which ``speed`` can be shed within the limits (inverse of
        :meth:`_reach`)."""
        v = max(speed, 0.0)
        return max(v * v / (2.0 * self.accel), math.sqrt(v**3 / self.jerk))

    def brake(self) -> None:
        """Come to rest on the line as soon as the limits allow: the leg now ends where the
        reference can stop from its speed now (a land-now brakes along its leg, in the
        corridor, instead of leaving it by the autopilot's own stopping path)."""
        if self.done:
            return
        self.length = min(self.length, self.s + self.stopping_distance(self.speed))
        u, d = self.unit, self.length
        self.end = offset(self.start, north=u[0] * d, east=u[1] * d, up=u[2] * d)

    def duration_left(self) -> float:
        """Seconds the reference needs from where it is to the end, unhindered."""
        if self.done:
            return 0.0
        steps = 100
        ds = (self.length - self.s) / steps
        return sum(ds / self.profile_speed(self.s + (i + 0.5) * ds) for i in range(steps))

    def profile_speed(self, s: float) -> float:
        """The reference's speed at along-track distance ``s``."""
        if s >= self.length:
            return 0.0
        accel_up = MIN_SPEED + self._reach(s)
        brake = self._reach(self.length - s)
        return max(MIN_SPEED, min(self.cruise, accel_up, brake))

    def duration(self, steps: int = 400) -> float:
        """Seconds the reference takes from start to end when nothing holds it back."""
        if self.length <= 0.0:
            return 0.0
        ds = self.length / steps
        return sum(ds / self.profile_speed((i + 0.5) * ds) for i in range(steps))

    def profile_rate(self, s: float) -> float:
        """The reference's acceleration at ``s`` (v dv/ds, numerically)."""
        h = 0.05
        lo, hi = max(s - h, 0.0), min(s + h, self.length)
        if hi <= lo:
            return 0.0
        dv = self.profile_speed(hi) - self.profile_speed(lo)
        return self.profile_speed(s) * dv / (hi - lo)

    def advance(self, clock_s: float, position: Position | None) -> Setpoint:
        """Move the reference to autopilot time ``clock_s`` given the drone's ``position``."""
        if self._clock is None or clock_s < self._clock:
            dt = 0.0  # first sample, or the autopilot rebooted: start counting again
        else:
            dt = min(clock_s - self._clock, MAX_STEP_S)
        self._clock = clock_s
        slow = 1.0
        if position is not None:
            lag = self.s - self.progress(position)
            slow = min(1.0, max(0.0, 1.0 - (lag - LAG_SLOW_M) / LAG_SPAN_M))
        self.speed = 0.0 if self.done else self.profile_speed(self.s) * slow
        self.s = min(self.length, self.s + self.speed * dt)
        self.rate = 0.0 if self.done else self.profile_rate(self.s) * slow * slow
        if self.done:
            self.speed = 0.0
        return self.setpoint()

    def setpoint(self) -> Setpoint:
        u, s, v, a = self.unit, self.s, self.speed, self.rate
        at = offset(self.start, north=u[0] * s, east=u[1] * s, up=u[2] * s)
        return Setpoint(at, (u[0] * v, u[1] * v, -u[2] * v), (u[0] * a, u[1] * a, -u[2] * a))


def line_speed(unit: tuple[float, float, float], limits: Limits) -> float:
    """Fastest speed along a line of direction ``unit`` within the horizontal, climb and
    descent limits (whichever binds first for its slope)."""
    horizontal = math.hypot(unit[0], unit[1])
    vertical = unit[2]
    best = math.inf
    if horizontal > 1e-9:
        best = limits.speed_h / horizontal
    if vertical > 1e-9:
        best = min(best, limits.speed_up / vertical)
    elif vertical < -1e-9:
        best = min(best, limits.speed_dn / -vertical)
    return best if math.isfinite(best) else limits.speed_h
