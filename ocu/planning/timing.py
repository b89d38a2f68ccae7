"""How long legs and rounds take: the agent's own speed profile along each leg.

The agent flies every leg as a reference that starts at rest on the leg's start, speeds up
within the acceleration and jerk limits (ArduCopter's WPNAV_ACCEL, WPNAV_JERK), holds the
fastest speed the leg's slope allows (WPNAV_SPEED horizontally, WPNAV_SPEED_UP / _DN
vertically, whichever binds first), and brakes to rest on its end, where the drone turns
(:class:`firmware_rules.Track`). A leg therefore takes longer than its length over its speed:
on soak20's legs (95 m of climb or descent each) the speeding up and braking add about a tenth
to the round. The schedule's phases, the revisit figures and the energy forecasts are all
built on these times, so they are the profile's, not ``length / speed``: the stagger of a plan
timed without them is off by up to that tenth of a round at the vertices passed late in one
drone's round and early in the other's.

The profile's speed at along-track distance ``s`` of a leg ``length`` metres long is

    max(MIN_SPEED, min(cruise, MIN_SPEED + reach(s), reach(length - s)))

with ``reach(d) = min(sqrt(2 accel d), cbrt(jerk d^2))`` (``Track.profile_speed``), and the
time is its integral ``ds / speed`` by the same midpoint rule ``Track.duration`` uses, here
for many legs at once (a test keeps the two equal).
"""

from __future__ import annotations

import numpy as np

from firmware_rules import MIN_TRACK_SPEED
from ocu.config import MissionConfig
from ocu.planning.geodesy import FloatArray

#: midpoint steps per leg (``Track.duration``'s)
STEPS = 400
#: legs integrated together (bounds the memory: STEPS doubles each)
_CHUNK = 4096


def line_speed(d: FloatArray, cfg: MissionConfig) -> FloatArray:
    """Fastest speed along legs of displacement ``d`` (..., 3) within the horizontal, climb
    and descent limits (whichever binds first for the slope)."""
    length = np.linalg.norm(d, axis=-1)
    safe = np.where(length > 0.0, length, 1.0)
    horiz = np.hypot(d[..., 0], d[..., 1]) / safe
    vert = d[..., 2] / safe
    with np.errstate(divide="ignore", over="ignore"):
        best = np.where(horiz > 1e-9, cfg.cruise_speed_mps / horiz, np.inf)
        best = np.where(vert > 1e-9, np.minimum(best, cfg.climb_speed_mps / vert), best)
        best = np.where(vert < -1e-9, np.minimum(best, cfg.descent_speed_mps / -vert), best)
    return np.asarray(np.where(np.isfinite(best), best, cfg.cruise_speed_mps), dtype=np.float64)


def profile_seconds(
    length: FloatArray, cruise: FloatArray, accel: float, jerk: float
) -> FloatArray:
    """Time the reference takes along straight legs from rest to rest (1-D arrays)."""
    out = np.zeros(length.shape)
    todo = np.flatnonzero(length > 0.0)
    u = (np.arange(STEPS) + 0.5) / STEPS
    for lo in range(0, todo.size, _CHUNK):
        idx = todo[lo : lo + _CHUNK]
        big_l, v = length[idx, None], cruise[idx, None]
        s = u[None, :] * big_l
        up = MIN_TRACK_SPEED + _reach(s, accel, jerk)
        down = _reach(big_l - s, accel, jerk)
        speed = np.maximum(MIN_TRACK_SPEED, np.minimum(v, np.minimum(up, down)))
        out[idx] = np.sum((big_l / STEPS) / speed, axis=1)
    return out


def _reach(d: FloatArray, accel: float, jerk: float) -> FloatArray:
    d = np.maximum(d, 0.0)
    return np.asarray(np.minimum(np.sqrt(2.0 * accel * d), np.cbrt(jerk * d * d)))


def leg_seconds(p0: FloatArray, p1: FloatArray, cfg: MissionConfig) -> FloatArray:
    """Flight time of legs p0 -> p1 (arrays (..., 3)), speeding up and braking included."""
    d = np.asarray(p1, dtype=np.float64) - np.asarray(p0, dtype=np.float64)
    shape = d.shape[:-1]
    flat = d.reshape(-1, 3)
    length = np.linalg.norm(flat, axis=1)
    cruise = line_speed(flat, cfg)
    # a plan's legs come in few shapes: integrate each (length, speed) once
    keys = np.round(np.column_stack([length, cruise]), 9)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    lengths: FloatArray = np.ascontiguousarray(uniq[:, 0], dtype=np.float64)
    speeds: FloatArray = np.ascontiguousarray(uniq[:, 1], dtype=np.float64)
    secs = profile_seconds(lengths, speeds, cfg.accel_mps2, cfg.jerk_mps3)
    return np.asarray(secs[inverse.reshape(-1)].reshape(shape), dtype=np.float64)
