"""The advisor: clearance per admissible n, and what it takes to reach the separation."""

from __future__ import annotations

import pytest

from ocu.planning.advisor import advise, circulation_clearance


def test_best_n_and_every_option_is_a_multiple_of_k() -> None:
    a = advise(k=4, radius=250.0, low=30.0, high=110.0, ceiling=120.0, requirement=9.0)
    assert [o.n for o in a.options] == [4 * q for q in range(2, 13)]
    assert a.best.clearance_m == max(o.clearance_m for o in a.options)
    assert a.best.ok


def test_advised_height_really_reaches_the_requirement() -> None:
    a = advise(k=5, radius=300.0, low=20.0, high=50.0, ceiling=200.0, requirement=9.0)
    assert not a.best.ok
    assert a.high_needed_m is not None
    assert a.high_needed_n is not None
    n = a.high_needed_n
    at = circulation_clearance(k=5, n=n, radius=300.0, low=20.0, high=a.high_needed_m)
    below = circulation_clearance(k=5, n=n, radius=300.0, low=20.0, high=a.high_needed_m - 0.5)
    assert at >= 9.0 > below
    assert "raise H" in a.words()


def test_too_many_drones_under_the_ceiling_is_impossible() -> None:
    # D/(k-1) bounds the clearance: 100 m / 19 = 5.3 m < 9 m whatever n or radius
    a = advise(k=20, radius=500.0, low=20.0, high=110.0, ceiling=120.0, requirement=9.0)
    assert a.high_needed_m is None and a.radius_needed_m is None
    assert all(o.clearance_m < 100.0 / 19 for o in a.options)
    assert "impossible" in a.words()


def test_clearance_scales_with_the_plan() -> None:
    base = circulation_clearance(k=4, n=8, radius=200.0, low=10.0, high=60.0)
    assert circulation_clearance(k=4, n=8, radius=400.0, low=20.0, high=120.0) == pytest.approx(
        2 * base
    )
