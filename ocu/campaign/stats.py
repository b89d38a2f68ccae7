"""The campaign's statistics: quantiles of per-run figures, and the violation rate's interval.

A campaign of n runs with x violating runs estimates the probability that a run violates as
x / n; the interval is Clopper-Pearson's exact binomial one (``scipy.stats.binomtest``), which
never covers less than its confidence, also at x = 0 (where it says how rare a violation can
be and still go unseen in n runs: below 1 - (alpha/2)^(1/n), about 3.7 / n at 95 %).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

QUANTILES = (0.0, 0.01, 0.05, 0.5, 0.95, 0.99, 1.0)
CONFIDENCE = 0.95


def quantiles(values: Sequence[float], qs: Sequence[float] = QUANTILES) -> dict[str, float]:
    """``{"p1": ..., "p50": ..., "min": ..., "max": ...}`` of ``values`` (linear interpolation)."""
    if not values:
        return {}
    got = np.quantile(np.asarray(values, dtype=float), qs)
    out: dict[str, float] = {}
    for q, v in zip(qs, got, strict=True):
        name = "min" if q == 0 else "max" if q == 1 else f"p{100 * q:g}"
        out[name] = round(float(v), 3)
    return out


def rate_interval(x: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The exact (Clopper-Pearson) two-sided interval of a rate seen x times in n."""
    if not 0 <= x <= n or n < 1:
        raise ValueError(f"a rate needs 0 <= x <= n and n >= 1, got x={x}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"a confidence is within 0..1 (both excluded), got {confidence}")
    from scipy.stats import binomtest

    ci = binomtest(x, n).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)
