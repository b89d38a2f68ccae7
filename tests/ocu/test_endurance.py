"""The endurance model and the recharge advisor (ocu.planning.endurance), on simulated time."""

from __future__ import annotations

import json
import subprocess
from functools import cache
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_rules import EnergyLog, EnergyPolicy, estimate
from ocu.config import load_mission
from ocu.planning.endurance import (
    GAP_TARGET,
    Shapes,
    advise_spares,
    cell_pattern,
    fly_rotation,
    pass_index,
    shapes,
    shared_passes,
    sortie,
)
from ocu.planning.plan import Plan, build_plan
from ocu.planning.rotation import LATE_SHARE
from ocu.planning.schedule import Schedule, launch_schedule
from ocu.soak.service import OCU

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@cache
def _soak20() -> tuple[Plan, Schedule, Shapes]:
    plan = build_plan(load_mission(CONFIGS / "soak20.toml"))
    sch = launch_schedule(plan)
    return plan, sch, shapes(plan, 0, sch)


def _sortie(wh: float, power: float = 240.0):  # type: ignore[no-untyped-def]
    return sortie(_soak20()[2], battery_wh=wh, power_w=power, climb_power_w=300.0,
                  climb_speed_mps=2.5)  # fmt: skip


@settings(max_examples=80, deadline=None)
@given(small=st.floats(20.0, 600.0), more=st.floats(0.0, 400.0))
def test_a_bigger_battery_never_flies_fewer_rounds(small: float, more: float) -> None:
    a, b = _sortie(small), _sortie(small + more)
    assert a.rounds <= b.rounds
    assert (a.rounds == 0) == (a.launch_need > 1.0)  # out and the first need: over a battery


@settings(max_examples=60, deadline=None)
@given(wh=st.floats(30.0, 600.0), power=st.floats(150.0, 400.0))
def test_the_first_decision_is_the_agents_own_prior(wh: float, power: float) -> None:
    """The advisor's first decision at i^1 is what firmware_rules.estimate says before any
    round was flown, from the takeoff's climb rate and the transit's power."""
    legs = _soak20()[2]
    one = sortie(legs, battery_wh=wh, power_w=power, climb_power_w=300.0, climb_speed_mps=2.5)
    per = 3600.0 * wh
    log = EnergyLog(
        start=0.0, climbed=0.0, climb_rate=300.0 / 2.5 / per,
        level_rate=power / per * legs.transit_s / legs.transit_m, level_power=power / per,
        home=0.0,
    )  # fmt: skip
    prior = estimate(log, EnergyPolicy(), round_legs=legs.round, back_legs=legs.back)
    assert prior is not None and abs(one.first_need - prior.need) < 1e-12


def test_a_rotation_pattern_keeps_neighbours_apart_whenever_one_is_found() -> None:
    """Departures at the pattern's slots never leave a shared vertex two passes in a row
    (the exact shared-pass rule), over many periods. Not every ring has one for every sortie
    length: example.toml's four drones need sorties of four rounds (the slots' differences
    round the ring must add up to a whole number of periods); then the stagger plans greedily."""
    found = set()
    for name, longest in (("soak20.toml", 3), ("example.toml", 3), ("example.toml", 4),
                          ("cells25.toml", 3)):  # fmt: skip
        plan = build_plan(load_mission(CONFIGS / name))
        sch = launch_schedule(plan)
        judges, origin = shared_passes(plan, sch), pass_index(sch)
        for cell in plan.cells:
            rota = cell_pattern(plan, sch, cell.index, longest=longest)
            if rota is None:
                continue
            found.add((name, longest, rota.period))
            judge = judges[cell.index]
            for i in range(cell.k):
                a, b = cell.first_drone + i, cell.first_drone + (i + 1) % cell.k
                for ma in range(rota.slot[a], 40, rota.period):
                    for mb in range(rota.slot[b], 40, rota.period):
                        pa = origin[a][0] + ma * origin[a][1]
                        pb = origin[b][0] + mb * origin[b][1]
                        wa, wb = (pa, pa + origin[a][1]), (pb, pb + origin[b][1])
                        assert not judge(a, wa, b, wb), (name, a, ma, b, mb)
    assert ("soak20.toml", 3, 4) in found and ("example.toml", 4, 5) in found, found
    assert not any(name == "example.toml" and n == 3 for name, n, _ in found)


def test_with_spares_enough_no_vertex_waits_more_than_a_round_and_without_them_it_does() -> None:
    plan, sch, _ = _soak20()
    t = float(sch.round_s.max())
    sorties = [_sortie(230.0)] * 60
    plenty = fly_rotation(plan, sorties, spares=30, hours=6.0, charge_s=1800.0, schedule=sch)
    assert plenty.worst_gap_s <= GAP_TARGET * t and plenty.unvisited_rounds == 0
    assert plenty.swaps > 20  # sorties of three rounds: each drone changed airframe many times
    none = fly_rotation(plan, sorties, spares=0, hours=6.0, charge_s=1800.0, schedule=sch)
    assert none.worst_gap_s > GAP_TARGET * t and none.unvisited_rounds > 0


def test_the_advised_spares_are_the_fewest_that_keep_every_gap_within_target() -> None:
    plan = _soak20()[0]
    a = advise_spares(plan, hours=4.0)
    assert a.advised is not None
    best, fewer = a.outcome(a.advised), a.outcome(a.advised - 1)
    assert best is not None and best.worst_gap_s <= GAP_TARGET * a.round_s and best.late == 0
    # one fewer misses the target, or keeps it only by launches that leave behind their
    # phases (flight's margin: advised on that edge, the 8-hour soak's swaps waited a round)
    assert fewer is not None
    assert fewer.worst_gap_s > GAP_TARGET * a.round_s or fewer.late > 0
    assert 0.0 < fewer.latest_s <= LATE_SHARE * a.round_s or fewer.late == 0
    assert "spare airframe(s)" in a.words()


def test_a_launch_found_a_little_past_its_phase_leaves_late_and_its_next_takes_it_back() -> None:
    """The advisor flies the late rule as the OCU does (Phases.next_launch): with too few
    spares, swaps leave up to LATE_SHARE of a round behind their phases instead of a round
    later, and no ID's lag adds up over its sorties (every pass stays within LATE_SHARE of
    its phase, on the schedule's round)."""
    plan, sch, _ = _soak20()
    t = float(sch.round_s.max())
    sorties = [_sortie(230.0)] * 60
    strict = fly_rotation(plan, sorties, spares=3, hours=6.0, charge_s=1800.0, schedule=sch)
    assert strict.late > 0 and strict.latest_s <= LATE_SHARE * t + 1e-6
    assert strict.drift_s <= LATE_SHARE * t + 1e-6  # (each lag taken back: none adds up)
    assert strict.worst_gap_s < 1.5 * t  # (a round later, its vertices waited 1.5 rounds)


def test_plan_advise_says_what_persistent_coverage_needs() -> None:
    out = subprocess.run(
        [OCU, "plan", "-c", str(CONFIGS / "soak20.toml"), "--advise", "--json"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)["rotation_advice"]
    assert got["advised_spares"] >= 1 and got["chargers"] >= 1
    assert got["sortie_rounds"]["min"] >= 3
    assert any(x["worst_over_round"] > GAP_TARGET for x in got["by_spares"])  # fewer: worse


def test_an_airframe_that_cannot_fly_a_round_is_named_by_the_advisor() -> None:
    plan = _soak20()[0]
    a = advise_spares(plan, batteries_wh=[230.0] * 5 + [40.0] + [230.0] * 14, hours=1.0)
    assert a.unfit == (5,) and a.advised is None
    assert "cannot fly one round" in a.words()
