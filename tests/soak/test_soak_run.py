"""The soak harness end to end: sitl + agents + ``ocu serve`` with faults (short version in CI;
``pytest -m slow`` flies an hour). Every figure comes from the ground-truth recording."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from ocu.soak.faults import FaultRates
from ocu.soak.harness import SoakOptions
from ocu.soak.report import render, run_soak

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
SOAK20 = Path(__file__).resolve().parents[2] / "configs" / "soak20.toml"


def _soak(workdir: Path, minutes: float, rates: FaultRates, seed: int) -> dict[str, Any]:
    opts = SoakOptions(
        mission_path=EXAMPLE,
        workdir=workdir,
        sim_s=minutes * 60,
        speedup=20.0,
        spares=rates.kills,
        seed=seed,
        rates=rates,
        launch="random",
    )  # fmt: skip  (random launches: a replacement then flies at once, within the check's time)
    report = run_soak(opts)
    print(render(report))
    return report


def _assert_promises_kept(report: dict[str, Any], rates: FaultRates) -> None:
    kinds = [f["kind"] for f in report["faults"]]
    # the faults really happened
    assert kinds.count("launch") == report["run"]["drones"]
    assert kinds.count("kill") == rates.kills and len(report["coverage_after_loss"]) == rates.kills
    assert len(report["ocu_restarts"]) == rates.ocu_kills
    assert kinds.count("link_cut") == rates.link_cuts
    assert kinds.count("link_loss") == rates.lossy_links
    # no two airborne drones ever closer than the separation: measured, not assumed
    sep = report["separation"]
    assert sep["pair_intervals_checked"] > 1000
    assert sep["min_m"] >= report["plan"]["separation_m"], sep
    assert sep["pair_seconds_below_separation"] == 0.0
    # every vertex visited, and still visited in the round after each loss
    assert report["revisits"]["never_visited"] == []
    for loss in report["coverage_after_loss"]:
        assert loss["judged"] and loss["missed_while_a_visitor_flew"] == [], loss
    # the spare, carried to the lost drone's pad, took its place and flew
    assert len(report["replacements"]) == rates.kills
    replaced = [c for c in report["commands"]["issued_list"] if c["kind"] == "replace"]
    assert all(c["effect"] == "airborne" for c in replaced if c["status"] == 200)
    assert report["commands"]["lost"] == []
    # a SIGKILLed OCU loses nothing it reported and knows every flying drone within 5 s
    assert report["database"]["missing_events"] == [] == report["database"]["changed_events"]
    assert report["database"]["events_seen"] > 12  # launches, loss, replacement, restarts...
    assert report["database"]["final_integrity"] == "ok"
    for r in report["ocu_restarts"]:
        assert r["integrity"] == "ok" and r["recovered_after_api_s"] is not None
        assert r["recovered_after_api_s"] <= 5.0
    # the flight stayed inside the corridor the certificate assumed (and no alarm said otherwise)
    c = report["corridor"]
    assert c["fraction_outside_corridor"] <= 0.001 and not c["beyond_corridor_and_gps_m"], c
    assert report["passed"], report["checks"]


def test_short_soak_keeps_every_promise(tmp_path: Path) -> None:
    rates = FaultRates(kills=1, link_cuts=1, lossy_links=1, ocu_kills=1)
    report = _soak(tmp_path, minutes=12, rates=rates, seed=3)
    _assert_promises_kept(report, rates)


@pytest.mark.slow
@pytest.mark.timeout(3600)  # (pyproject's 300 s is CI's bound per test: a soak of an hour is not)
def test_hour_long_soak_keeps_every_promise(tmp_path: Path) -> None:
    rates = FaultRates(kills=2, link_cuts=4, lossy_links=4, ocu_kills=3)
    report = _soak(tmp_path, minutes=60, rates=rates, seed=7)
    _assert_promises_kept(report, rates)


@pytest.mark.slow
@pytest.mark.timeout(4 * 3600)  # (x5 on two cores: 96 min; x3 on a busy machine: 160)
def test_eight_hours_of_recharges_leave_no_vertex_waiting_more_than_a_round(tmp_path: Path) -> None:
    """soak20 for 8 simulated hours with the advised spares (and one per loss), batteries of
    195-265 Wh charged for their used share of 30 minutes, the usual faults: every vertex is
    revisited within 1.1 rounds throughout, recharges and swaps included (issue 16)."""
    rates = FaultRates(kills=1, link_cuts=2, lossy_links=2, ocu_kills=2)
    base = SoakOptions(
        mission_path=SOAK20, workdir=tmp_path, sim_s=8 * 3600.0, speedup=10.0, spares=1,
        seed=20, rates=rates, battery_wh=(195.5, 264.5), wind_mps=3.0, gust_mps=0.5,
        gps_noise_m=(0.02, 0.05),
    )  # fmt: skip
    from dataclasses import replace

    from ocu.soak.harness import Soak

    advised = Soak(base).advice().advised
    assert advised is not None
    report = run_soak(replace(base, spares=advised + rates.kills))
    print(render(report))
    rot = report["rotation"]
    assert rot["swaps"] > 20
    assert rot["steady"]["worst_over_round"] <= 1.1, rot
    assert rot["steady"]["rounds_unvisited"] == 0, rot
    assert report["passed"], report["checks"]


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_launched_on_the_schedule_the_whole_fleet_keeps_the_staggered_theory(
    tmp_path: Path,
) -> None:
    """soak20 launched on the plan's staggered schedule, batteries that outlast the run and the
    rotation off (on, the pattern's drones land at their slots, the first of them at their
    first pass even with these batteries, so the whole fleet is never up at once): the worst
    revisit gap with every drone airborne is within 1.15 x the staggered theory, in the
    soak's wind and GPS noise (issue 16)."""
    rates = FaultRates(kills=0, link_cuts=0, lossy_links=0, ocu_kills=0)
    opts = SoakOptions(
        mission_path=SOAK20, workdir=tmp_path, sim_s=40 * 60.0, speedup=10.0, spares=0,
        seed=20, rates=rates, battery_wh=(900.0, 900.0), wind_mps=3.0, gust_mps=0.5,
        gps_noise_m=(0.02, 0.05), rotation=False,
    )  # fmt: skip
    report = run_soak(opts)
    print(render(report))
    rot = report["rotation"]
    assert rot["launch"] == "schedule" and rot["swaps"] == 0 == rot["staggered"], rot
    assert rot["full_fleet_over_staggered_theory"] is not None, report["revisits"]
    assert rot["full_fleet_over_staggered_theory"] <= 1.15, rot
    assert report["passed"], report["checks"]
