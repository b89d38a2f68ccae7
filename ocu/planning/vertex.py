"""Vertex placement: n vertices equally spaced counter-clockwise on a circle.

Theorem 5.1 needs the vertices *evenly spaced*: an uneven but convex polygon can have two legs
that truly intersect, so the plan starts from this layout and every edit is re-certified.
"""

from __future__ import annotations

import math

import numpy as np

from ocu.planning.geodesy import FloatArray


def math_angle(bearing_deg: float) -> float:
    """Compass bearing (degrees clockwise from north) -> ENU angle (radians CCW from east)."""
    return math.radians(90.0 - bearing_deg)


def place_on_circle(
    *, center: tuple[float, float], radius: float, n: int, bearing_deg: float
) -> FloatArray:
    """(n, 2) ENU positions: vertex 0 at ``bearing_deg`` from the centre, then CCW."""
    theta = math_angle(bearing_deg) + 2.0 * np.pi * np.arange(n) / n
    return np.stack(
        [center[0] + radius * np.cos(theta), center[1] + radius * np.sin(theta)], axis=-1
    )
