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


def turn_sines(xy: FloatArray) -> FloatArray:
    """Sine of the turn at each vertex j (from edge j-1->j to edge j->j+1); > 0 is left."""
    prev = xy - np.roll(xy, 1, axis=0)
    nxt = np.roll(xy, -1, axis=0) - xy
    cross = prev[:, 0] * nxt[:, 1] - prev[:, 1] * nxt[:, 0]
    norms = np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1)
    sines: FloatArray = np.asarray(cross / np.where(norms > 0, norms, 1.0), dtype=np.float64)
    out: FloatArray = sines * (norms > 0)
    return out


def convexity_problem(xy: FloatArray) -> str | None:
    """None if v_0..v_{n-1} (CCW) is strictly convex, else what is wrong, in words."""
    sines = turn_sines(xy)
    bad = np.flatnonzero(sines <= MIN_TURN_SINE)
    if bad.size:
        j = int(bad[0])
        if abs(sines[j]) <= MIN_TURN_SINE:
            return f"vertices {(j - 1) % len(xy)}, {j}, {(j + 1) % len(xy)} are collinear"
        return f"the polygon turns the wrong way at vertex {j} (it is no longer convex)"
    prev = xy - np.roll(xy, 1, axis=0)
    heading = np.arctan2(prev[:, 1], prev[:, 0])
    turning = float(np.sum(np.mod(np.roll(heading, -1) - heading, 2 * np.pi)))
    if abs(turning - 2 * np.pi) > 1e-6:
        return "the polygon winds around more than once (it crosses itself)"
    return None
