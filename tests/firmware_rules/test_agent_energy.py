"""The energy decision of rules 3/5 (pure): what a battery sample says, what a flight measured,
and whether another round is flown — for drones of any capacity and speed."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_rules import (
    BatteryReading,
    EnergyLog,
    EnergyPolicy,
    LegShape,
    Source,
    another_round,
    best_source,
    estimate,
    meter,
    preflight_ok,
    used_fraction,
)

fractions = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
pcts = st.floats(min_value=0.0, max_value=100.0, allow_nan=False)
policies = st.builds(
    EnergyPolicy,
    reserve=st.floats(min_value=0.0, max_value=0.5),
    round_margin=st.floats(min_value=1.0, max_value=2.0),
    return_factor=st.floats(min_value=1.0, max_value=4.0),
)
ROUND = [LegShape(60.0, up=20.0), LegShape(104.0, down=20.0)] * 2
BACK = [LegShape(20.0), LegShape(0.0, down=20.0)]


# ------------------------------------------------------------------------ battery samples
@given(
    pct=st.none() | pcts,
    mah=st.none() | st.floats(min_value=0.0, max_value=20_000.0),
    cap=st.none() | st.floats(min_value=100.0, max_value=20_000.0),
    hj=st.none() | st.floats(min_value=0.0, max_value=50_000.0),
    wh=st.none() | st.floats(min_value=1.0, max_value=500.0),
)
def test_used_fraction_is_the_most_pessimistic_known_estimate(
    pct: float | None, mah: float | None, cap: float | None, hj: float | None, wh: float | None
) -> None:
    used = used_fraction(
        BatteryReading(remaining_pct=pct, consumed_mah=mah, consumed_hj=hj),
        capacity_mah=cap, capacity_wh=wh,
    )  # fmt: skip
    known = []
    if pct is not None:
        known.append(1.0 - pct / 100.0)
    if mah is not None and cap is not None:
        known.append(mah / cap)
    if hj is not None and wh is not None:
        known.append(hj / 36.0 / wh)
    if not known:
        assert used is None
        return
    assert used is not None and 0.0 <= used <= 1.0
    assert used == pytest.approx(min(max(max(known), 0.0), 1.0))


def test_unknown_fields_and_missing_capacity_give_no_estimate() -> None:
    assert used_fraction(BatteryReading()) is None
    assert used_fraction(BatteryReading(consumed_mah=500.0)) is None  # capacity unknown
    assert used_fraction(BatteryReading(consumed_hj=900.0), capacity_wh=0.0) is None
    assert used_fraction(BatteryReading(remaining_pct=40.0)) == pytest.approx(0.6)


def test_costs_are_metered_on_the_finest_source_with_its_resolution() -> None:
    full = BatteryReading(remaining_pct=80.0, consumed_mah=1000.0, consumed_hj=180.0)
    assert best_source(full, capacity_mah=5000.0, capacity_wh=60.0) is Source.ENERGY
    assert best_source(full, capacity_mah=5000.0) is Source.CHARGE
    assert best_source(full) is Source.PERCENT
    assert best_source(BatteryReading()) is None
    assert meter(full, Source.ENERGY, capacity_wh=60.0) == pytest.approx((1 / 12, 1 / 2160))
    assert meter(full, Source.CHARGE, capacity_mah=5000.0) == pytest.approx((0.2, 0.0002))
    assert meter(full, Source.PERCENT) == pytest.approx((0.2, 0.01))
    assert meter(BatteryReading(remaining_pct=50.0), Source.CHARGE, capacity_mah=5000.0) is None


def test_a_coarse_gauge_never_measures_a_free_climb() -> None:
    # a big battery on a per-cent gauge: the takeoff and transit show no change at all
    log = EnergyLog().took_off(0.10, resolution=0.01).climb_done(0.10, 20.0)
    log = log.at_home(0.10, transit_m=20.0)
    assert log.climb_rate == pytest.approx(0.01 / 20.0)
    assert log.level_rate == pytest.approx(0.01 / 20.0)
    log = log.at_home(0.16, 0.0)
    assert log.rounds == pytest.approx((0.07,))
    est = estimate(log, EnergyPolicy(), round_legs=ROUND, back_legs=BACK)
    assert est is not None and est.round == pytest.approx(0.07)


# --------------------------------------------------------------------------- the ledger
@given(st.lists(fractions, min_size=2, max_size=12))
def test_rounds_are_measured_between_passes_of_home(samples: list[float]) -> None:
    used = sorted(samples)
    log = EnergyLog().took_off(used[0]).climb_done(used[0], 20.0)
    for u in used[1:]:
        log = log.at_home(u, transit_m=20.0)
    assert log.home == used[-1]
    assert len(log.rounds) == len(used) - 2  # the first arrival closes the transit
    assert log.rounds == pytest.approx([b - a for a, b in itertools.pairwise(used[1:])])
    assert all(r >= 0 for r in log.rounds)


@given(
    cost=st.floats(min_value=0.02, max_value=0.3),
    noise=st.lists(st.floats(min_value=0.9, max_value=1.0), min_size=50, max_size=50),
    faster=st.floats(min_value=1.0, max_value=1.4),
    policy=st.builds(
        EnergyPolicy,
        reserve=st.floats(min_value=0.0, max_value=0.3),
        round_margin=st.floats(min_value=1.0, max_value=1.3),
        return_factor=st.floats(min_value=1.0, max_value=4.0),
    ),
)
def test_a_round_costs_what_the_decisions_gauge_lost_over_it(
    cost: float, noise: list[float], faster: float, policy: EnergyPolicy
) -> None:
    """Costs metered on one gauge while the decision reads another that falls ``faster``
    (charge against energy as the voltage sags): every round costs at least the decision's
    fall, so a go on the most expensive round so far, with the next round no dearer on the
    decision's gauge, still arrives at i^1 with the way back and the reserve."""
    used = gauge = 0.02
    log = EnergyLog().took_off(0.0).climb_done(0.01, 20.0).at_home(used, 20.0, gauge=gauge)
    drops: list[float] = []
    for share in noise:
        have = 1.0 - gauge
        est = estimate(log, policy, round_legs=ROUND, back_legs=BACK)
        assert est is not None
        if drops and not another_round(have, est):
            return  # landed by energy
        metered = cost * share
        drop = metered * faster
        if drops and drop <= max(drops):
            assert have - drop >= est.back + policy.reserve - 1e-9, (have, drop, est)
        used, gauge = used + metered, gauge + drop
        drops.append(drop)
        log = log.at_home(used, gauge=gauge)
        assert log.rounds[-1] >= drop - 1e-12 and log.rounds[-1] >= metered - 1e-12


def test_rates_come_from_the_takeoff_and_the_transit() -> None:
    log = EnergyLog().took_off(0.02).climb_done(0.04, 20.0).at_home(0.05, transit_m=25.0)
    assert log.climb_rate == pytest.approx(0.001)
    assert log.level_rate == pytest.approx(0.0004)
    short = EnergyLog().took_off(0.0).climb_done(0.02, 20.0).at_home(0.03, transit_m=1.0)
    assert short.level_rate is None  # too short to measure: the climb rate stands in
    est = estimate(short, EnergyPolicy(), round_legs=ROUND, back_legs=BACK)
    assert est is not None and est.round == pytest.approx(sum(x.horizontal for x in ROUND) * 0.001)


def test_nothing_measured_means_no_estimate_and_no_round() -> None:
    assert estimate(EnergyLog(), EnergyPolicy(), round_legs=ROUND, back_legs=BACK) is None
    assert another_round(0.99, None) is False
    assert another_round(None, None) is False


# --------------------------------------------------------------------------- the decision
@given(policies, fractions, fractions)
def test_another_round_only_if_it_and_the_way_back_leave_the_reserve(
    policy: EnergyPolicy, have: float, round_cost: float
) -> None:
    log = EnergyLog().took_off(0.0).climb_done(0.02, 20.0).at_home(0.03, 20.0)
    log = log.at_home(0.03 + round_cost * 0.5, 0.0)
    est = estimate(log, policy, round_legs=ROUND, back_legs=BACK)
    assert est is not None and est.measured
    go = another_round(have, est)
    assert go == (have - policy.round_margin * est.round - est.back >= policy.reserve - 1e-12)
    # monotone: more energy never turns a yes into a no
    assert not go or another_round(min(have + 0.1, 1.0), est)


@given(policies)
def test_the_most_expensive_measured_round_is_the_estimate(policy: EnergyPolicy) -> None:
    log = EnergyLog().took_off(0.0).climb_done(0.02, 20.0)
    for u in (0.03, 0.13, 0.28, 0.36):
        log = log.at_home(u, 20.0)
    est = estimate(log, policy, round_legs=ROUND, back_legs=BACK)
    assert est is not None and est.round == pytest.approx(0.15)


def _fly(
    capacity_wh: float, *, climb_wh_m: float, level_wh_m: float, efficiency: float,
    back_share: float, policy: EnergyPolicy,
) -> tuple[int, float]:  # fmt: skip
    """A synthetic flight (20 m climb, 20 m transit, the ROUND legs, the BACK legs) of a drone
    whose true per-metre costs are ``climb_wh_m`` / ``level_wh_m``. Its round really costs
    ``efficiency`` (<= 1) times what those rates predict leg by leg, its way back
    ``back_share`` (<= 1) of the agent's estimate. Returns (rounds flown, left at landing)."""

    def legs_wh(legs: list[LegShape]) -> float:
        return sum(
            max(s.horizontal * level_wh_m, s.up * climb_wh_m, s.down * climb_wh_m) for s in legs
        )

    round_wh = efficiency * legs_wh(ROUND)
    back_wh = back_share * policy.return_factor * legs_wh(BACK)
    used_wh = 20.0 * climb_wh_m
    log = EnergyLog().took_off(0.0).climb_done(used_wh / capacity_wh, 20.0)
    used_wh += 20.0 * level_wh_m
    rounds = 0
    while True:
        log = log.at_home(used_wh / capacity_wh, 20.0)
        est = estimate(log, policy, round_legs=ROUND, back_legs=BACK)
        if not another_round(1.0 - used_wh / capacity_wh, est):
            break
        used_wh += round_wh
        rounds += 1
        assert rounds < 10_000
    return rounds, 1.0 - (used_wh + back_wh) / capacity_wh


@given(
    cap=st.floats(min_value=5.0, max_value=100.0),
    climb=st.floats(min_value=0.02, max_value=0.1),
    level_share=st.floats(min_value=0.05, max_value=1.0),
    efficiency=st.floats(min_value=0.5, max_value=1.0),
    back_share=st.floats(min_value=0.3, max_value=1.0),
    policy=policies,
)
def test_any_capacity_lands_with_its_reserve_and_a_bigger_battery_never_lands_sooner(
    cap: float, climb: float, level_share: float, efficiency: float, back_share: float,
    policy: EnergyPolicy,
) -> None:  # fmt: skip
    kw = dict(climb_wh_m=climb, level_wh_m=climb * level_share, efficiency=efficiency,
              back_share=back_share, policy=policy)  # fmt: skip
    rounds, left = _fly(cap, **kw)  # type: ignore[arg-type]
    if rounds > 0:
        assert left >= policy.reserve - 1e-9
    bigger, _ = _fly(cap * 1.5, **kw)  # type: ignore[arg-type]
    assert bigger >= rounds


def test_a_slower_drone_pays_more_per_round_and_flies_fewer_rounds() -> None:
    policy = EnergyPolicy()
    fast, _ = _fly(15.5, climb_wh_m=0.03, level_wh_m=0.008, efficiency=0.75, back_share=0.6,
                   policy=policy)  # fmt: skip
    slow, _ = _fly(15.5, climb_wh_m=0.045, level_wh_m=0.012, efficiency=0.75, back_share=0.6,
                   policy=policy)  # fmt: skip
    assert fast > slow >= 1


# ------------------------------------------------------------------------------ preflight
@given(policies, fractions)
def test_preflight_without_history_wants_more_than_the_reserve(
    policy: EnergyPolicy, have: float
) -> None:
    assert preflight_ok(have, policy) == (have > policy.reserve)
    assert preflight_ok(None, policy) is False


def test_preflight_with_history_wants_enough_for_one_round() -> None:
    policy = EnergyPolicy()
    log = EnergyLog().took_off(0.0).climb_done(0.02, 20.0).at_home(0.03, 20.0).at_home(0.15, 0.0)
    last = estimate(log, policy, round_legs=ROUND, back_legs=BACK)
    assert last is not None
    need = last.need + last.back / policy.return_factor
    assert preflight_ok(need + 0.01, policy, last)
    assert not preflight_ok(need - 0.01, policy, last)
    assert math.isfinite(need)
