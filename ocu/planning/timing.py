"""How long legs and rounds take: a simple autopilot model.

A copter flying a straight 3-D leg is limited by its horizontal speed and by its climb or
descent rate (ArduCopter's WPNAV_SPEED, WPNAV_SPEED_UP, WPNAV_SPEED_DN): the leg takes
``max(horizontal / v, climb / v_up, descent / v_down)``.
"""

from __future__ import annotations

import numpy as np

from ocu.config import MissionConfig
from ocu.planning.geodesy import FloatArray


def leg_seconds(p0: FloatArray, p1: FloatArray, cfg: MissionConfig) -> FloatArray:
    """Flight time of legs p0 -> p1 (arrays (..., 3))."""
    d = p1 - p0
    horiz = np.hypot(d[..., 0], d[..., 1]) / cfg.cruise_speed_mps
    up = np.maximum(d[..., 2], 0.0) / cfg.climb_speed_mps
    down = np.maximum(-d[..., 2], 0.0) / cfg.descent_speed_mps
    return np.asarray(np.maximum(horiz, np.maximum(up, down)), dtype=np.float64)
