"""A launch from somewhere other than the drone's pad gets its own clearance check."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocu.config import load_mission
from ocu.planning.plan import build_plan
from ocu.safety.launch_path import launch_path

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = build_plan(load_mission(ROOT / "configs" / "example.toml"))
SOAK20 = build_plan(load_mission(ROOT / "configs" / "soak20.toml"))


def _brute(plan, drone: int, start: np.ndarray) -> float:  # type: ignore[no-untyped-def]
    """Dense sampling of the path against dense sampling of every other drone's legs."""
    cell, i = plan.cell_of(drone)
    above = np.array([start[0], start[1], cell.low])
    u = np.linspace(0, 1, 400)[:, None]
    path = np.vstack([start + u * (above - start), above + u * (cell.low_point(i) - above)])
    legs = plan.legs
    best = np.inf
    for p0, p1, owner in zip(legs.p0, legs.p1, legs.owner, strict=True):
        if owner == drone:
            continue
        pts = p0 + np.linspace(0, 1, 400)[:, None] * (p1 - p0)
        d = np.linalg.norm(path[:, None, :] - pts[None, :, :], axis=-1).min()
        best = min(best, float(d))
    return best


def test_from_the_pad_it_is_the_certified_access_path() -> None:
    for d in range(EXAMPLE.drones):
        p = launch_path(EXAMPLE, d, EXAMPLE.pads[d] + np.array([1.5, 0.0, 0.0]))  # corridor 2 m
        assert p.from_pad and p.ok and "certified" in p.describe()
        off = launch_path(EXAMPLE, d, EXAMPLE.pads[d] + np.array([3.0, 0.0, 0.0]))
        assert not off.from_pad  # beyond the 2 m corridor: its own path, measured
        assert off.ok == (off.min_m >= off.requirement_m)


def test_a_spare_at_the_site_may_cross_another_drones_leg() -> None:
    site = np.zeros(3)
    paths = [launch_path(SOAK20, d, site) for d in range(SOAK20.drones)]
    bad = [p for p in paths if not p.ok]
    assert bad and min(p.min_m for p in bad) < 0.05  # some all but cross a leg
    assert all(p.min_m >= p.requirement_m for p in paths if p.ok)
    worst = min(bad, key=lambda p: p.min_m)
    assert "below the required" in worst.describe() and "drone" in worst.nearest


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 3), st.floats(-400, 400), st.floats(-150, 900))
def test_clearance_matches_brute_force(drone: int, east: float, north: float) -> None:
    start = np.array([east, north, 0.0])
    got = launch_path(EXAMPLE, drone, start).min_m
    want = _brute(EXAMPLE, drone, start)
    assert got <= want + 1e-9 and want - got < 1.5  # sampling at <= ~1 m resolution
