"""Editing rule 1 of Section VI: the polygon v_0..v_{n-1} must stay *strictly* convex.

Strict: three collinear vertices already let an a1 leg meet an a2 leg. A polygon whose every
turn is a left turn is convex exactly when its exterior angles add up to one full turn (a
star polygon turns left everywhere too, but winds twice or more).
"""

from __future__ import annotations

import math

import numpy as np

from ocu.planning.geodesy import FloatArray

#: smallest sine of a turn that counts as a turn (below it the vertices are collinear)
MIN_TURN_SINE = 1e-9


def _turns(xy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(sine, exterior angle) of the turn at each vertex j (edge j-1->j to edge j->j+1)."""
    edge = np.diff(xy, axis=0, append=xy[:1])  # edge j: v_j -> v_{j+1}
    prev = np.roll(edge, 1, axis=0)
    cross = prev[:, 0] * edge[:, 1] - prev[:, 1] * edge[:, 0]
    dot = prev[:, 0] * edge[:, 0] + prev[:, 1] * edge[:, 1]
    norms = np.hypot(prev[:, 0], prev[:, 1]) * np.hypot(edge[:, 0], edge[:, 1])
    sines: FloatArray = cross / np.where(norms > 0, norms, np.inf)
    return sines, np.arctan2(cross, dot)


def convexity_problem(xy: FloatArray) -> str | None:
    """None if v_0..v_{n-1} (CCW) is strictly convex, else what is wrong, in words."""
    sines, angles = _turns(xy)
    bad = np.flatnonzero(sines <= MIN_TURN_SINE)
    if bad.size:
        j = int(bad[0])
        if abs(sines[j]) <= MIN_TURN_SINE:
            return f"vertices {(j - 1) % len(xy)}, {j}, {(j + 1) % len(xy)} are collinear"
        return f"the polygon turns the wrong way at vertex {j} (it is no longer convex)"
    if abs(float(angles.sum()) - 2 * np.pi) > 1e-6:
        return "the polygon winds around more than once (it crosses itself)"
    return None


def _turn(a: FloatArray, b: FloatArray, c: FloatArray) -> tuple[float, float]:
    """(sine, exterior angle) of the turn at b on the way a -> b -> c, in plain floats."""
    ux, uy = float(b[0] - a[0]), float(b[1] - a[1])
    vx, vy = float(c[0] - b[0]), float(c[1] - b[1])
    cross, dot = ux * vy - uy * vx, ux * vx + uy * vy
    norms = math.hypot(ux, uy) * math.hypot(vx, vy)
    return (cross / norms if norms > 0 else 0.0), math.atan2(cross, dot)


def moved_convexity_problem(
    old_xy: FloatArray, new_xy: FloatArray, j: int, old_problem: str | None
) -> str | None:
    """:func:`convexity_problem` of ``new_xy``, which is ``old_xy`` with vertex j moved.

    If the old polygon was strictly convex only the turns at j-1, j, j+1 change, so the check
    is local: those three turns and the total turning (the old one was exactly one turn).
    """
    n = len(new_xy)
    if old_problem is not None or n < 5:
        return convexity_problem(new_xy)
    turning = 2 * math.pi
    for v in ((j - 1) % n, j, (j + 1) % n):
        a, b, c = (v - 1) % n, v, (v + 1) % n
        sine, angle = _turn(new_xy[a], new_xy[b], new_xy[c])
        if sine <= MIN_TURN_SINE:
            if abs(sine) <= MIN_TURN_SINE:
                return f"vertices {a}, {v}, {c} are collinear"
            return f"the polygon turns the wrong way at vertex {v} (it is no longer convex)"
        turning += angle - _turn(old_xy[a], old_xy[b], old_xy[c])[1]
    if abs(turning - 2 * math.pi) > 1e-6:
        return "the polygon winds around more than once (it crosses itself)"
    return None
