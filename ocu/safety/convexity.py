"""Editing rule 1 of Section VI: the polygon v_0..v_{n-1} must stay *strictly* convex.

Strict: three collinear vertices already let an a1 leg meet an a2 leg. A polygon whose every
turn is a left turn is convex exactly when its exterior angles add up to one full turn (a
star polygon turns left everywhere too, but winds twice or more).
"""

from __future__ import annotations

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


def turn_sines(xy: FloatArray) -> FloatArray:
    """Sine of the turn at each vertex j; > 0 is a left turn, 0 for a repeated vertex."""
    return _turns(xy)[0]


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
    near = np.array([(j - 2) % n, (j - 1) % n, j, (j + 1) % n, (j + 2) % n])
    old_a = _turns(old_xy[near])[1]
    new_s, new_a = _turns(new_xy[near])
    for pos in (1, 2, 3):
        if new_s[pos] <= MIN_TURN_SINE:
            v = int(near[pos])
            if abs(new_s[pos]) <= MIN_TURN_SINE:
                return f"vertices {(v - 1) % n}, {v}, {(v + 1) % n} are collinear"
            return f"the polygon turns the wrong way at vertex {v} (it is no longer convex)"
    turning = 2 * np.pi - float(old_a[1:4].sum()) + float(new_a[1:4].sum())
    if abs(turning - 2 * np.pi) > 1e-6:
        return "the polygon winds around more than once (it crosses itself)"
    return None
