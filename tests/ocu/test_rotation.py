"""The recharge rotation's rules (ocu.planning.rotation) against brute force on simulated time."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ocu.planning.rotation import (
    Duty,
    Pattern,
    SharedPasses,
    departure_s,
    neighbours,
    plan_departures,
    planned,
    retire_now,
    rotation,
    unvisited,
)

T = 600.0


@settings(max_examples=300, deadline=None)
@given(
    left=st.floats(0.0, 1.0), cost=st.floats(0.01, 0.6), need=st.floats(0.05, 0.9),
    share=st.floats(0.0, 1.0),
)  # fmt: skip
def test_the_forecast_departure_is_the_first_pass_the_energy_rule_turns_home(
    left: float, cost: float, need: float, share: float
) -> None:
    now, nxt = 1000.0, 1000.0 + share * T
    got = departure_s(now_s=now, next_pass_s=nxt, round_s=T, left=left, round_cost=cost, need=need)
    have, m = left - cost * share, 0  # the rule, pass by pass: home at the first short one
    while have - m * cost >= need:
        m += 1
    assert math.isclose(got, nxt + m * T, abs_tol=1e-6)


def _passes(phase: float, x: float, leave: int, away: int, horizon: float) -> list[float]:
    """A drone passing i^1 at phase + m T: its passes over a vertex x after i^1, for every round
    it flew (none while its ID is away, from pass ``leave`` for ``away`` rounds)."""
    out = []
    m = 0
    while phase + m * T < horizon:
        if not leave <= m < leave + away or (x == 0.0 and m == leave):  # i^1: passed, then left
            out.append(phase + m * T + x)
        m += 1
    return out


@settings(max_examples=400, deadline=None)
@given(
    phase_b=st.floats(0.0, T - 1.0), x=st.floats(0.0, T - 1.0), y=st.floats(0.0, T - 1.0),
    ma=st.integers(2, 8), mb=st.integers(2, 8), ka=st.integers(1, 3), kb=st.integers(1, 3),
)  # fmt: skip
def test_shared_passes_say_exactly_when_a_vertex_misses_two_passes_in_a_row(
    phase_b: float, x: float, y: float, ma: int, mb: int, ka: int, kb: int
) -> None:
    s = (phase_b + y - x) % T  # from a's pass to b's, when both fly
    assume(0.1 * T < s < 0.9 * T)  # passes alternate a, b (a staggered cell)
    wa = (ma * T, ma * T + ka * T)
    wb = (phase_b + mb * T, phase_b + mb * T + kb * T)
    horizon = 14 * T
    times = sorted(_passes(0.0, x, ma, ka, horizon) + _passes(phase_b, y, mb, kb, horizon))
    gaps = np.diff([t for t in times if T <= t <= horizon - 2 * T])
    rule = SharedPasses(T, {(0, 1): [(x, y)]})
    assume(abs(gaps.max() - T) > 1e-6)  # a gap of exactly one round is a tie: either is right
    assert rule(0, wa, 1, wb) == bool(gaps.max() > T)
    assert rule(1, wb, 0, wa) == rule(0, wa, 1, wb)  # either way round


def _ring(k: int):  # type: ignore[no-untyped-def]
    return lambda d: neighbours(0, k, d)


def _judge(k: int) -> SharedPasses:
    """Neighbours half a round apart at their one shared vertex (the staggered schedule)."""
    return SharedPasses(T, {(a, (a + 1) % k): [(0.25 * T, 0.75 * T)] for a in range(k)})


@settings(max_examples=200, deadline=None)
@given(
    k=st.integers(3, 12), data=st.data(),
)  # fmt: skip
def test_planned_departures_come_at_passes_never_later_than_the_battery_says(
    k: int, data: st.DataObject
) -> None:
    duties = {}
    for d in range(k):
        nxt = data.draw(st.floats(0.0, T)) + 10 * T
        rounds = data.draw(st.integers(0, 6))
        duties[d] = Duty(d, T, nxt + rounds * T, None, nxt)
    plan = plan_departures(duties, _ring(k), clashes=_judge(k))
    for d, duty in duties.items():
        at = plan[d]
        assert at is not None and duty.depart_s is not None and duty.next_pass_s is not None
        assert at <= duty.depart_s + 1e-9  # the onboard decision is never delayed
        m = (at - duty.next_pass_s) / T
        assert m >= -1e-9 and abs(m - round(m)) < 1e-9  # a pass of its own
    told = retire_now(duties, _ring(k), clashes=_judge(k))
    assert all(abs(plan[d] - duties[d].next_pass_s) < 1e-6 for d in told)  # type: ignore[operator]
    # the service's one call gives both from one plan, the same as the two calls
    assert rotation(duties, _ring(k), clashes=_judge(k)) == (
        told,
        planned(duties, _ring(k), clashes=_judge(k)),
    )


@given(k=st.integers(3, 12))
def test_forecasts_that_do_not_clash_land_nobody_early(k: int) -> None:
    # each drone leaves two rounds after the one before it: never together
    duties = {d: Duty(d, T, 2 * T * (d + 1) + 10 * T, None, 10 * T) for d in range(k)}
    assert retire_now(duties, _ring(k), clashes=_judge(k)) == []
    assert plan_departures(duties, _ring(k), clashes=_judge(k)) == {
        d: x.depart_s for d, x in duties.items()
    }


@given(k=st.sampled_from([4, 6, 8, 10, 20]), rounds=st.integers(3, 6))
def test_drones_due_home_together_are_staggered_apart(k: int, rounds: int) -> None:
    """Launched together with equal batteries every drone would leave at the same pass, and
    every vertex would wait a round and a half; planned, no neighbours are away together."""
    duties = {d: Duty(d, T, 10 * T + rounds * T, None, 10 * T) for d in range(k)}
    judge = _judge(k)
    pairs = [(d, (d + 1) % k) for d in range(k)]
    assert len(unvisited(duties, pairs, judge)) == k  # as forecast: every pair clashes
    plan = plan_departures(duties, _ring(k), clashes=judge)
    placed = {d: Duty(d, T, plan[d], (plan[d] or 0.0) + T) for d in duties}
    assert unvisited(placed, pairs, judge) == []
    told = retire_now(duties, _ring(k), clashes=judge)  # those due at the next pass, now
    assert told == [d for d in duties if plan[d] == 10 * T]
    assert len(told) < k  # the last to leave keeps its battery's forecast


@given(k=st.sampled_from([4, 6, 8, 10, 20]), rounds=st.integers(3, 6))
def test_the_operators_forecast_gives_every_departure_its_return(k: int, rounds: int) -> None:
    """The forecast served and alarmed on (:func:`planned`) is the plan the rotation placed:
    with an airframe ready at every departure each ID is away one round, and no vertex waits.
    (A departure kept as its battery forecast it was served with no return: its window ran to
    the end of time and every neighbour of it was alarmed as away together.)"""
    duties = {d: Duty(d, T, 10 * T + rounds * T, None, 10 * T) for d in range(k)}
    judge = _judge(k)
    pairs = [(d, (d + 1) % k) for d in range(k)]

    def one_round(d: Duty, at: float) -> float:
        return T

    fc = planned(duties, _ring(k), away_s=one_round, clashes=judge)
    for d in fc.values():
        assert d.depart_s is not None and d.back_s is not None
        assert math.isclose(d.back_s, d.depart_s + T)
    assert any(fc[d].depart_s == duties[d].depart_s for d in duties)  # (one kept its forecast)
    assert unvisited(fc, pairs, judge) == []


def test_an_id_on_its_way_home_is_forecast_back_when_an_airframe_can_take_it_over() -> None:
    """Drone 0 has left its cycle and flies home; the OCU times the airframe that takes its ID
    over once it has landed. Meanwhile its return is what ``away_s`` says, not never: its
    neighbour leaving two rounds later is not away together with it."""
    k = 3
    duties = {
        0: Duty(0, T, 9.9 * T, None),  # flying home: its return not known yet
        1: Duty(1, T, 12.0 * T, None, 10.0 * T),
        2: Duty(2, T, 14.0 * T, None, 10.5 * T),
    }
    judge = SharedPasses(T, {(a, (a + 1) % k): [(0.25 * T, 0.75 * T)] for a in range(k)})
    fc = planned(duties, _ring(k), away_s=lambda d, at: T, clashes=judge)
    assert fc[0].back_s is not None and math.isclose(fc[0].back_s, 10.9 * T)
    assert unvisited(fc, [(0, 1), (1, 2), (2, 0)], judge) == []
    # ... and where no airframe takes over for long, the clash is still forecast
    late = planned(duties, _ring(k), away_s=lambda d, at: 4 * T if d.drone == 0 else T,
                   clashes=judge)  # fmt: skip
    assert [a.drones for a in unvisited(late, [(0, 1), (1, 2), (2, 0)], judge)] == [(0, 1), (2, 0)]


@settings(max_examples=200, deadline=None)
@given(
    k=st.integers(3, 12), period=st.integers(2, 5), data=st.data(),
    round_s=st.floats(30.0, 700.0),
)  # fmt: skip
def test_departures_planned_on_the_wall_clock_are_those_planned_from_zero(
    k: int, period: int, data: st.DataObject, round_s: float
) -> None:
    """The service plans on the wall clock (~1.8e9 s), the advisor from 0: the same duties,
    shifted, get the same departures, shifted. (A whole number of rounds read as 1.99999999
    at 1.8e9 s sent a drone home at once: every first sortie of the 8-hour soak was cut.)"""
    slot = {d: data.draw(st.integers(0, period - 1)) for d in range(k)}
    rounds = {d: data.draw(st.integers(0, 6)) for d in range(k)}
    # phases on a grid of elevenths (+0.37): no two drones' passes, shifted by the judge's
    # quarter rounds or the windows' 0.6 of a round, tie exactly (a tie either way is right,
    # and at 1.8e9 s a phase of 1e-14 rounds is lost: hypothesis found one)
    phase = {d: (data.draw(st.integers(0, 10)) + 0.37) / 11.0 * round_s for d in range(k)}

    def plan(base: float) -> dict[int, float | None]:
        duties = {
            d: Duty(d, round_s, base + phase[d] + (1 + rounds[d]) * round_s, None,
                    base + phase[d] + round_s)
            for d in range(k)
        }  # fmt: skip

        def index(d: int, at: float) -> int:
            return round((at - base - phase[d]) / round_s)

        rota = (Pattern(period, slot), index)
        return plan_departures(duties, _ring(k), clashes=_judge_at(k, round_s), rota=rota)

    base = 1_798_066_000.0 + data.draw(st.floats(0.0, 1e5))
    at_zero, on_wall = plan(0.0), plan(base)
    for d in range(k):
        a, b = at_zero[d], on_wall[d]
        assert a is not None and b is not None
        assert abs((b - base) - a) < 1e-3, (d, a, b - base)


def _judge_at(k: int, round_s: float) -> SharedPasses:
    return SharedPasses(
        round_s, {(a, (a + 1) % k): [(0.25 * round_s, 0.75 * round_s)] for a in range(k)}
    )


def test_leaving_a_pass_before_a_slot_still_keeps_clear_of_the_neighbours() -> None:
    """A drone due home (by its battery) at the pass just before its pattern's slot is sent one
    pass earlier, so that its next sortie can reach the slot after. That pass was taken without
    asking whether it kept clear of the neighbours: in the soak, drones 5 and 6 were both told
    home at their second pass and the vertices they share waited 1.69 rounds. It is taken only
    when clear; else the battery's pass stands (and the clash is forecast)."""
    k = 4
    duties = {
        1: Duty(1, T, 10 * T, None, 10 * T, told=True),  # leaving at its next pass, fixed
        0: Duty(0, T, 12 * T, None, 10 * T),  # its battery: home at index 2 (its slot is 3)
        2: Duty(2, T, 40 * T, None, 10 * T + 0.5 * T),
        3: Duty(3, T, 40 * T, None, 10 * T + 0.5 * T),
    }

    def index(d: int, at: float) -> int:
        return round((at - duties[d].next_pass_s) / T)  # type: ignore[operator]

    rota = (Pattern(4, {0: 3, 1: 1, 2: 0, 3: 2}), index)
    judge = _judge_at(k, T)
    # one pass earlier (11 T) drone 0 misses the vertex it shares with drone 1 half a round
    # after drone 1 does: two misses in a row
    assert judge(0, (11 * T, 12 * T), 1, (10 * T, 11 * T))
    plan = plan_departures(duties, _ring(k), clashes=judge, rota=rota)
    assert plan[0] == 12 * T
    # with the neighbour far away, the pass before the slot is taken as before
    duties[1] = Duty(1, T, 30 * T, None, 10 * T, told=True)
    assert plan_departures(duties, _ring(k), clashes=judge, rota=rota)[0] == 11 * T


def test_a_drone_its_battery_brings_home_at_its_slot_is_told_so_too() -> None:
    """A drone whose battery is forecast to bring it home at its next pass, a pass of its
    pattern's slot, is told to land there as well: the forecast can be short of what the
    airframe holds, and left to its battery it flew on a round, off its slot (the soak's
    4-round airframes forecast at 3). Off its slot, or with no pattern, it is left to its
    battery: telling it would change nothing the pattern wants."""
    k = 4
    duties = {
        0: Duty(0, T, 10 * T, None, 10 * T),  # its battery: home at its next pass
        1: Duty(1, T, 40 * T, None, 10 * T + 0.5 * T),
        2: Duty(2, T, 40 * T, None, 10 * T),
        3: Duty(3, T, 40 * T, None, 10 * T + 0.5 * T),
    }

    def index(d: int, at: float) -> int:
        return round((at - duties[d].next_pass_s) / T)  # type: ignore[operator]

    judge = _judge_at(k, T)
    on_slot = (Pattern(4, {0: 0, 1: 2, 2: 0, 3: 2}), index)
    off_slot = (Pattern(4, {0: 1, 1: 3, 2: 1, 3: 3}), index)
    assert 0 in retire_now(duties, _ring(k), clashes=judge, rota=on_slot)
    assert 0 not in retire_now(duties, _ring(k), clashes=judge, rota=off_slot)
    assert 0 not in retire_now(duties, _ring(k), clashes=judge)
    told, _ = rotation(duties, _ring(k), clashes=judge, rota=on_slot)
    assert 0 in told
    # one already told is not told again
    duties[0] = Duty(0, T, 10 * T, None, 10 * T, told=True)
    assert 0 not in retire_now(duties, _ring(k), clashes=judge, rota=on_slot)
