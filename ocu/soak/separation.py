"""The minimum 3-D separation ever flown between two airborne drones, from ground truth.

Between two samples each drone is taken to move in a straight line at constant speed (samples
are 0.2 simulated seconds apart: well under a second of flight), so the closest approach of a
pair within a sample interval is the minimum of ``|d0 + u (d1 - d0)|`` over ``u`` in [0, 1],
with ``d`` their relative position: exact for that motion, and never above the sampled
distances. Only pairs airborne at both ends of an interval count (drones parked on their pads
are apart by the pad layout, which the certificate checks separately).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocu.planning.geodesy import FloatArray
from ocu.soak.truth import Truth

_CHUNK = 4096  # sample intervals per vectorised block


def closest_approach(d0: FloatArray, d1: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per row: the minimum of |d0 + u (d1 - d0)| over u in [0, 1], and that u."""
    dd = d1 - d0
    ll = np.einsum("...i,...i->...", dd, dd)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(ll > 0.0, -np.einsum("...i,...i->...", d0, dd) / ll, 0.0)
    u = np.clip(u, 0.0, 1.0)
    gap = d0 + u[..., None] * dd
    return np.sqrt(np.einsum("...i,...i->...", gap, gap)), u


def time_within(d0: FloatArray, d1: FloatArray, r: float) -> FloatArray:
    """Per row: the fraction of the interval in which |d0 + u (d1 - d0)| < r (u in [0, 1])."""
    dd = d1 - d0
    a = np.einsum("...i,...i->...", dd, dd)
    b = 2.0 * np.einsum("...i,...i->...", d0, dd)
    c = np.einsum("...i,...i->...", d0, d0) - r * r
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.clip((-b - root) / (2.0 * a), 0.0, 1.0)
        hi = np.clip((-b + root) / (2.0 * a), 0.0, 1.0)
    moving = np.where(disc > 0.0, hi - lo, 0.0)
    # a relative motion below a nanometre per metre is no motion: the quadratic is then
    # ill-conditioned (a distance of exactly r read as "within" all along)
    still = a <= 1e-18 * (1.0 + np.einsum("...i,...i->...", d0, d0))
    return np.asarray(np.where(still, (c < 0.0).astype(float), moving), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class Separation:
    """The closest approach of the run, and how long any pair was closer than required."""

    min_m: float  #: inf when no two drones were ever airborne together
    at_sim_s: float
    pair: tuple[int, int]  #: sysids
    altitudes_m: tuple[float, float]
    pair_seconds_below: float  #: simulated seconds closer than ``required_m``, summed over pairs
    required_m: float
    pairs_checked: int  #: pair-intervals examined

    def as_dict(self) -> dict[str, object]:
        return {
            "min_m": None if not np.isfinite(self.min_m) else round(self.min_m, 3),
            "at_sim_s": round(self.at_sim_s, 2),
            "pair_sysids": list(self.pair),
            "altitudes_m": [round(a, 2) for a in self.altitudes_m],
            "pair_seconds_below_separation": round(self.pair_seconds_below, 3),
            "separation_m": self.required_m,
            "pair_intervals_checked": self.pairs_checked,
        }


def min_separation(truth: Truth, required_m: float) -> Separation:
    """The run's minimum separation between any two airborne drones."""
    s_count, a_count = truth.pos.shape[0], truth.pos.shape[1]
    ia, ib = np.triu_indices(a_count, k=1)
    best = (np.inf, 0.0, (0, 0), (0.0, 0.0))
    below = 0.0
    checked = 0
    dt = np.diff(truth.sim)
    for s0 in range(0, max(s_count - 1, 0), _CHUNK):
        s1 = min(s0 + _CHUNK, s_count - 1)
        up = truth.airborne[s0 : s1 + 1]
        both = up[:-1, ia] & up[:-1, ib] & up[1:, ia] & up[1:, ib]  # (chunk, pairs)
        if not both.any():
            continue
        p = truth.pos[s0 : s1 + 1]
        rel = p[:, ia] - p[:, ib]  # (chunk+1, pairs, 3)
        dist, u = closest_approach(rel[:-1], rel[1:])
        dist = np.where(both, dist, np.inf)
        checked += int(both.sum())
        close = both & (dist < required_m)
        if close.any():
            frac = time_within(rel[:-1][close], rel[1:][close], required_m)
            below += float((frac * np.broadcast_to(dt[s0:s1, None], close.shape)[close]).sum())
        flat = int(np.argmin(dist))
        si, pi = divmod(flat, dist.shape[1])
        if dist[si, pi] < best[0]:
            s = s0 + si
            t = float(truth.sim[s] + u[si, pi] * dt[s])
            a, b = int(ia[pi]), int(ib[pi])
            w = float(u[si, pi])  # the altitudes at the closest approach, not at the sample
            za = (1 - w) * truth.pos[s, a, 2] + w * truth.pos[s + 1, a, 2]
            zb = (1 - w) * truth.pos[s, b, 2] + w * truth.pos[s + 1, b, 2]
            alts = (float(za), float(zb))
            best = (float(dist[si, pi]), t, (truth.sysids[a], truth.sysids[b]), alts)
    return Separation(
        min_m=best[0], at_sim_s=best[1], pair=best[2], altitudes_m=best[3],
        pair_seconds_below=below, required_m=required_m, pairs_checked=checked,
    )  # fmt: skip
