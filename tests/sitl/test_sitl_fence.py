"""The stand-in's fence plan check and point test (sitl._fence), against what ArduCopter 4.5.5
SITL was seen to do: one polygon of 69 points is stored, of 70 is "Fence exceeds storage size";
a polygon of fewer than 3 points or cut short is refused; a point is inside by the even-odd rule
(the quick accept near the centre agrees with it everywhere)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from sitl._fence import _inside, _Polygon, validate
from sitl._mission_items import FENCE, MissionItem

INCLUSION = 5001


def _polygon(n: int, count: int | None = None) -> list[MissionItem]:
    return [
        MissionItem(seq=i, frame=0, command=INCLUSION, param1=float(count or n),
                    x=round(1e7 * (40 + 1e-3 * math.cos(2 * math.pi * i / n))),
                    y=round(1e7 * (-74 + 1e-3 * math.sin(2 * math.pi * i / n))),
                    mission_type=FENCE)
        for i in range(n)
    ]  # fmt: skip


def test_a_fence_is_checked_whole_as_arducopter_checks_it() -> None:
    assert validate(_polygon(69)) == []
    assert validate(_polygon(70)) == ["Fence exceeds storage size"]
    assert validate(_polygon(2)) == ["Invalid vertex count (2)", "Fence validation failed"]
    assert validate(_polygon(4, count=5)) == ["Incomplete polygon", "Fence validation failed"]
    assert validate(_polygon(4) + _polygon(3)) == []  # two polygons


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 40), st.floats(-200, 200), st.floats(-200, 200), st.floats(0.2, 1.0))
def test_the_quick_accept_agrees_with_the_even_odd_rule(
    n: int, north: float, east: float, squash: float
) -> None:
    ring = [(100 * math.cos(2 * math.pi * k / n), 100 * squash * math.sin(2 * math.pi * k / n))
            for k in range(n)]  # fmt: skip
    poly = _Polygon.of(ring, inclusion=True)
    assert poly.inner > 0  # a convex ring holds its centre
    assert poly.contains(north, east) == _inside(ring, north, east)
