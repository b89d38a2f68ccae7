"""The telemetry budget's arithmetic (ocu/link/budget.py): rates that fit a radio, never below
what the safety monitor needs, and an honest 'does not fit' with the most airframes that would."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.link.budget import MARGIN, Want, fixed_bps, plan_rates, wire_bytes
from ocu.service.telemetry import STATUS_WANTS

M = mavlink
POS = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


def _cost(intervals: dict[int, float], signed: bool, agent: float | None) -> float:
    return fixed_bps(signed=signed, agent_report_s=agent) + sum(
        wire_bytes(m, signed=signed) / iv for m, iv in intervals.items()
    )


@settings(max_examples=300, deadline=None)
@given(
    budget=st.floats(100.0, 200_000.0),
    n=st.integers(1, 400),
    signed=st.booleans(),
    agent=st.one_of(st.none(), st.floats(0.5, 30.0)),
)
def test_a_plan_fits_its_budget_or_says_it_does_not_at_the_slowest_rates(
    budget: float, n: int, signed: bool, agent: float | None
) -> None:
    plan = plan_rates(STATUS_WANTS, budget_bps=budget, airframes=n, signed=signed,
                      agent_report_s=agent)  # fmt: skip
    by_id = {w.msgid: w for w in STATUS_WANTS}
    for msgid, iv in plan.intervals.items():  # never faster than wanted, never slower than
        w = by_id[msgid]  # the slowest accepted: positions at 2 Hz at least
        assert w.interval_s * (1 - 1e-9) <= iv <= w.longest_s * (1 + 1e-9)
    assert plan.intervals[POS] <= 0.5 + 1e-9
    per = _cost(plan.intervals, signed, agent)
    assert plan.planned_bps == pytest.approx(per * n)
    if plan.fits:
        assert plan.planned_bps <= MARGIN * budget * (1 + 1e-6)
    else:  # it does not fit even at the slowest rates, and says how many would
        assert plan.factor == 0.0
        assert plan.max_airframes < n
    slowest = {w.msgid: w.longest_s for w in STATUS_WANTS}
    cap = plan.max_airframes
    assert cap * _cost(slowest, signed, agent) <= MARGIN * budget * (1 + 1e-9)
    assert (cap + 1) * _cost(slowest, signed, agent) > MARGIN * budget * (1 - 1e-9)


@settings(max_examples=200, deadline=None)
@given(budget=st.floats(500.0, 100_000.0), n=st.integers(1, 200))
def test_more_airframes_on_a_link_never_get_faster_rates(budget: float, n: int) -> None:
    a = plan_rates(STATUS_WANTS, budget_bps=budget, airframes=n)
    b = plan_rates(STATUS_WANTS, budget_bps=budget, airframes=n + 1)
    for m in a.intervals:
        assert b.intervals[m] >= a.intervals[m] * (1 - 1e-12)


def test_a_roomy_link_gets_every_wanted_rate_and_a_57k_radio_holds_a_handful() -> None:
    roomy = plan_rates(STATUS_WANTS, budget_bps=1e6, airframes=10)
    assert roomy.factor == 1.0 and roomy.intervals == {w.msgid: w.interval_s for w in STATUS_WANTS}
    # one 57.6 kbit/s radio (7 200 B/s): positions at 2 Hz alone are 80 B/s a drone, the
    # agents' 1 Hz report ~400: 100 drones cannot fit, and the plan says how many can
    sik = plan_rates(STATUS_WANTS, budget_bps=7200, airframes=100)
    assert not sik.fits and 0 < sik.max_airframes < 20
    assert plan_rates(STATUS_WANTS, budget_bps=7200, airframes=sik.max_airframes).fits


def test_wire_sizes_are_mavlink2_frames() -> None:
    assert wire_bytes(POS) == 12 + 28
    assert wire_bytes(POS, signed=True) == 12 + 28 + 13
    with pytest.raises(ValueError, match="interval"):
        Want(POS, 1.0, 0.5)
