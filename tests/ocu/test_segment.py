"""Segment-to-segment distance: exact reference and the fast kernel, against brute sampling."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ocu.safety.segment import PairKernel, segment_distance

coord = st.floats(min_value=-1000, max_value=1000, allow_nan=False, width=64)
point = arrays(np.float64, (3,), elements=coord)


@st.composite
def segment_pair(draw: st.DrawFn) -> tuple[np.ndarray, ...]:
    p0, p1, q0, q1 = (draw(point) for _ in range(4))
    shape = draw(st.sampled_from(["free", "parallel", "point", "collinear", "touching"]))
    if shape == "parallel":
        q1 = q0 + draw(st.floats(-3, 3)) * (p1 - p0)
    elif shape == "point":
        q1 = q0.copy()
    elif shape == "collinear":
        d = p1 - p0
        q0 = p0 + draw(st.floats(-2, 2)) * d
        q1 = p0 + draw(st.floats(-2, 2)) * d
    elif shape == "touching":
        q0 = p0 + draw(st.floats(0, 1)) * (p1 - p0)
    return p0, p1, q0, q1


def _sampled_min(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    s = np.linspace(0, 1, 201)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    return float(np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min())


@settings(max_examples=300)
@given(segment_pair())
def test_exact_distance_is_attained_and_minimal(pair: tuple[np.ndarray, ...]) -> None:
    p0, p1, q0, q1 = pair
    d, s, t = segment_distance(p0, p1, q0, q1)
    assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
    a = p0 + s * (p1 - p0)
    b = q0 + t * (q1 - q0)
    # the figure is a real distance between points on the two segments ...
    assert abs(float(np.linalg.norm(a - b)) - float(d)) <= 1e-9 * (1 + float(d))
    # ... and no sampled pair of points is closer. Near-parallel segments are ill-conditioned:
    # the answer is good to about 1e-8 of the coordinates' size (a micrometre at 100 m), which
    # is what the tolerance allows; a wrong branch errs by metres.
    tol = 1e-8 * (1.0 + float(max(np.abs(np.concatenate([p0, p1, q0, q1])).max(), d)))
    assert float(d) <= _sampled_min(p0, p1, q0, q1) + tol
    # symmetric in the order of the segments and of their ends
    assert abs(float(segment_distance(q1, q0, p1, p0)[0]) - float(d)) <= tol


@settings(max_examples=300)
@given(segment_pair())
def test_kernel_matches_exact(pair: tuple[np.ndarray, ...]) -> None:
    p0, p1, q0, q1 = pair
    if min(np.linalg.norm(p1 - p0), np.linalg.norm(q1 - q0)) < 1e-6:
        return  # the kernel serves legs of positive length only
    kernel = PairKernel(np.stack([p0, q0]), np.stack([p1, q1]), np.array([0, 1]))
    d2 = kernel.squared(np.array([0]), np.array([1]))[0, 0]
    exact = float(segment_distance(p0, p1, q0, q1)[0])
    assert abs(d2 - exact**2) <= kernel.tol_sq + 1e-12 * exact**2


def test_kernel_masks_pairs_of_one_drone() -> None:
    p0 = np.array([[0.0, 0, 0], [0, 5, 0], [0, 10, 0]])
    p1 = p0 + np.array([10.0, 0, 0])
    kernel = PairKernel(p0, p1, np.array([7, 7, 8]))
    d2 = kernel.squared(np.array([0, 1, 2]))
    assert np.isinf(d2[0, 0]) and np.isinf(d2[0, 1]) and np.isinf(d2[1, 0])
    assert d2[0, 2] == 100.0 and d2[1, 2] == 25.0


def test_known_distances() -> None:
    # skew perpendicular lines 3 m apart, crossing in plan view
    d, s, t = segment_distance(
        np.array([-1.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0.0, -1, 3]), np.array([0, 1, 3])
    )
    assert (float(d), float(s), float(t)) == (3.0, 0.5, 0.5)
    # parallel, overlapping, 2 m apart
    d, _, _ = segment_distance(
        np.array([0.0, 0, 0]), np.array([10.0, 0, 0]), np.array([5.0, 2, 0]), np.array([15, 2, 0])
    )
    assert abs(float(d) - 2.0) < 1e-12
    # collinear, disjoint: gap between the near ends
    d, _, _ = segment_distance(
        np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([4.0, 0, 0]), np.array([9, 0, 0])
    )
    assert abs(float(d) - 3.0) < 1e-12
