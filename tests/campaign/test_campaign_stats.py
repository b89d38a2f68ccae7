"""The campaign's statistics: the exact binomial interval of the violation rate, and quantiles."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ocu.campaign.stats import CONFIDENCE, quantiles, rate_interval

SETTINGS = settings(max_examples=80, deadline=None)


@st.composite
def x_of_n(draw: st.DrawFn) -> tuple[int, int]:
    n = draw(st.integers(1, 2000))
    return draw(st.integers(0, n)), n


@SETTINGS
@given(xn=x_of_n())
def test_the_interval_holds_the_rate_seen_and_lies_in_0_1(xn: tuple[int, int]) -> None:
    x, n = xn
    lo, hi = rate_interval(x, n)
    assert 0.0 <= lo <= x / n <= hi <= 1.0
    assert lo < hi  # an exact interval is never a point
    assert (lo == 0.0) == (x == 0)
    assert (hi == 1.0) == (x == n)


@SETTINGS
@given(n=st.integers(1, 5000))
def test_none_seen_in_n_bounds_the_rate_by_the_rule_of_three(n: int) -> None:
    lo, hi = rate_interval(0, n)
    alpha = 1.0 - CONFIDENCE
    assert lo == 0.0
    assert math.isclose(hi, 1.0 - (alpha / 2) ** (1.0 / n), rel_tol=0.0, abs_tol=1e-9)
    if n >= 100:  # about 3.7 / n at 95 %
        assert 3.5 / n < hi < 3.8 / n


@SETTINGS
@given(xn=x_of_n())
def test_the_interval_is_symmetric_in_violations_and_clean_runs(xn: tuple[int, int]) -> None:
    x, n = xn
    lo, hi = rate_interval(x, n)
    lo_c, hi_c = rate_interval(n - x, n)
    assert math.isclose(lo, 1.0 - hi_c, abs_tol=1e-9)
    assert math.isclose(hi, 1.0 - lo_c, abs_tol=1e-9)


@SETTINGS
@given(
    xn=x_of_n(),
    conf=st.tuples(st.floats(0.5, 0.999), st.floats(0.5, 0.999)).map(sorted),
)
def test_more_confidence_gives_a_wider_interval(xn: tuple[int, int], conf: list[float]) -> None:
    x, n = xn
    low_conf, high_conf = conf
    assume(high_conf - low_conf > 1e-3)
    lo1, hi1 = rate_interval(x, n, low_conf)
    lo2, hi2 = rate_interval(x, n, high_conf)
    assert lo2 <= lo1 + 1e-12 and hi1 <= hi2 + 1e-12
    assert hi2 - lo2 > hi1 - lo1


@SETTINGS
@given(n=st.integers(2, 3000))
def test_more_violations_move_the_interval_up(n: int) -> None:
    a, b = rate_interval(n // 3, n), rate_interval(n // 3 + 1, n)
    assert a[0] < b[0] and a[1] < b[1]


def test_the_textbook_values() -> None:
    lo, hi = rate_interval(1, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.0025, 0.4450)
    # 0 of 30: the rule of three's bound, exactly 1 - 0.025^(1/30)
    lo, hi = rate_interval(0, 30)
    assert lo == 0.0 and math.isclose(hi, 0.11570, abs_tol=1e-5)
    # 5 of 5 (every run violated): the mirror of 0 of 5
    lo, hi = rate_interval(5, 5)
    assert math.isclose(lo, 1.0 - rate_interval(0, 5)[1], abs_tol=1e-12) and hi == 1.0


@pytest.mark.parametrize(("x", "n"), [(-1, 10), (11, 10), (0, 0), (1, 0), (0, -3)])
def test_a_rate_needs_0_le_x_le_n_and_n_ge_1(x: int, n: int) -> None:
    with pytest.raises(ValueError, match="0 <= x <= n and n >= 1"):
        rate_interval(x, n)


@pytest.mark.parametrize("confidence", [0.0, 1.0, 1.5, -0.1, math.nan])
def test_a_confidence_outside_0_1_is_refused(confidence: float) -> None:
    with pytest.raises(ValueError, match="confidence"):
        rate_interval(1, 10, confidence)


# --- quantiles ---------------------------------------------------------------------------------

KEYS = ["min", "p1", "p5", "p50", "p95", "p99", "max"]
VALUES = st.lists(
    st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False), min_size=1, max_size=300
)


@SETTINGS
@given(values=VALUES)
def test_quantiles_are_ordered_and_end_at_the_data_extremes(values: list[float]) -> None:
    q = quantiles(values)
    assert list(q) == KEYS
    got = [q[k] for k in KEYS]
    assert got == sorted(got)
    assert q["min"] == round(min(values), 3)
    assert q["max"] == round(max(values), 3)
    assert all(isinstance(v, float) for v in got)


@SETTINGS
@given(values=VALUES)
def test_quantiles_do_not_depend_on_the_order_of_the_runs(values: list[float]) -> None:
    assert quantiles(values) == quantiles(list(reversed(values))) == quantiles(sorted(values))


def test_quantiles_interpolate_linearly() -> None:
    q = quantiles([float(v) for v in range(101)])  # 0..100: pN is N
    assert q == {"min": 0.0, "p1": 1.0, "p5": 5.0, "p50": 50.0, "p95": 95.0, "p99": 99.0,
                 "max": 100.0}  # fmt: skip
    assert quantiles([1.0, 2.0])["p50"] == 1.5
    assert quantiles([2.34567])["p50"] == 2.346  # rounded to the millimetre


def test_no_values_no_quantiles() -> None:
    assert quantiles([]) == {}
