"""The campaign report, its envelope and plots, from hand-built attempt outcomes (no flight)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocu.campaign.attempt import Outcome, sample_of
from ocu.campaign.engine import Progress, Results
from ocu.campaign.envelope import campaign_envelope, write_envelope
from ocu.campaign.plots import plot_campaign
from ocu.campaign.report import WORST, Certificate, build_report, render
from ocu.campaign.spec import Campaign, load_campaign
from ocu.campaign.stats import quantiles, rate_interval
from ocu.cli.soak import GPS_NOISE_M, GUST_MPS, WIND_MPS
from ocu.errors import CorridorError
from ocu.safety.envelope import check_corridor, load_envelope

MISSION = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
CERT = Certificate(clearance_m=13.5, separation_m=5, corridor_m=2)
PNG = b"\x89PNG\r\n\x1a\n"
CHECKS = (
    "every_drone_launched", "faults_performed", "separation", "inside_corridor",
    "every_vertex_visited", "coverage_after_loss", "losses_replaced", "commands_lost",
    "data_lost", "recovery_within_5s",
)  # fmt: skip


def campaign(
    tmp: Path, runs: int, soak: str = "wind = [0.0, 8.0]\ngust = [0.5, 1.5]\n"
) -> Campaign:
    path = tmp / f"campaign-{runs}.toml"
    path.write_text(
        f'[campaign]\nmission = "{MISSION}"\nruns = {runs}\nseed = 7\n\n[soak]\n{soak}',
        encoding="utf-8",
    )
    return load_campaign(path)


def soak_report(
    *,
    min_m: float | None = 12.0,
    max_xt: float = 1.0,
    p99: float | None = None,
    p999: float | None = None,
    outside: float = 0.0,
    tracked: float = 600.0,
    failed: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The parts of a real `ocu soak` report (ocu.soak.report.build_report) a campaign reads."""
    checks = {c: c not in failed for c in CHECKS}
    return {
        "run": {"mission": str(MISSION), "drones": 6, "seed": 3, "sim_s": 600.0, "wall_s": 31.0,
                "speedup_asked": 20.0, "speedup_achieved": 19.35},
        "plan": {"certified_clearance_m": 13.5, "separation_m": 5.0, "corridor_m": 2.0,
                 "round_s": 240.0},
        "separation": {"min_m": min_m, "at_sim_s": 321.4, "pair_sysids": [2, 5],
                       "altitudes_m": [30.0, 35.0], "pair_seconds_below_separation": 0.6,
                       "separation_m": 5.0, "pair_intervals_checked": 9000},
        "corridor": {"corridor_m": 2.0, "max_cross_track_m": max_xt,
                     "p99_cross_track_m": 0.5 * max_xt if p99 is None else p99,
                     "p999_cross_track_m": 0.8 * max_xt if p999 is None else p999,
                     "fraction_outside_corridor": outside, "max_fraction_outside": 0.001,
                     "seconds_tracked": tracked},
        "revisits": {}, "rotation": {}, "commands": {}, "database": {}, "faults": [],
        "checks": checks,
        "passed": all(checks.values()),
    }  # fmt: skip


def outcome(run: int, number: int = 1, sample: dict[str, Any] | None = None, **kw: Any) -> Outcome:
    fields: dict[str, Any] = {
        "workdir": f"/tmp/c/runs/{run:04d}/attempt-{number}", "host": "node-a",
        "started": 1.7e9 + run, "wall_s": 40.0, "exit_code": None if sample is None else 0,
        "reason": None if sample is not None else "timed out after 900 s (ended with SIGTERM)",
    }  # fmt: skip
    fields.update(kw)
    return Outcome(run=run, number=number, sample=sample, **fields)


def results_of(attempts: list[Outcome], wall_s: float = 360.0) -> Results:
    """As the engine keeps them: every attempt as it ended, and each run's last."""
    final = {}
    for a in sorted(attempts, key=lambda a: (a.run, a.number)):
        final[a.run] = a
    return Results(attempts=attempts, final=final, wall_s=wall_s, workers=4, engine="test")


# --- sample_of ---------------------------------------------------------------------------------


def test_sample_of_keeps_the_figures_of_a_soak_report() -> None:
    s = sample_of(soak_report(min_m=7.25, max_xt=1.9, p99=0.7, p999=1.2, outside=2e-4,
                              tracked=512.5))  # fmt: skip
    assert s == {
        "min_separation_m": 7.25, "min_separation_pair": [2, 5], "min_separation_at_s": 321.4,
        "pair_seconds_below_separation": 0.6, "max_cross_track_m": 1.9,
        "p99_cross_track_m": 0.7, "p999_cross_track_m": 1.2,
        "fraction_outside_corridor": 2e-4, "seconds_tracked": 512.5,
        "separation_breached": False, "corridor_breached": False,
        "violation": False, "failed_checks": [], "passed": True,
        "sim_s": 600.0, "speedup_achieved": 19.35,
        "certified_clearance_m": 13.5, "separation_m": 5.0, "corridor_m": 2.0,
    }  # fmt: skip


@pytest.mark.parametrize(
    ("failed", "min_m", "violation"),
    [
        ((), 12.0, False),
        (("separation",), 3.0, True),
        (("inside_corridor",), 12.0, True),
        (("separation", "inside_corridor"), 3.0, True),
        (("data_lost", "commands_lost"), 12.0, False),  # a failed soak, but no violation
        # no two drones ever airborne at once: the soak's criterion fails, nothing was breached
        (("separation",), None, False),
    ],
)
def test_a_violation_is_a_breach_of_separation_or_corridor(
    failed: tuple[str, ...], min_m: float | None, violation: bool
) -> None:
    s = sample_of(soak_report(failed=failed, min_m=min_m))
    assert s["violation"] is violation
    assert s["separation_breached"] is (min_m is not None and min_m < 5.0)
    assert s["corridor_breached"] is ("inside_corridor" in failed)
    assert s["failed_checks"] == sorted(failed)
    assert s["passed"] is (not failed)


# --- build_report ------------------------------------------------------------------------------


@pytest.fixture
def mixed(tmp_path: Path) -> tuple[Campaign, Results]:
    """8 runs: 0 too close, 2 never measured, 3 measured at its retry, 4 outside the corridor,
    5 a failed soak criterion that is no violation; the rest clean."""
    c = campaign(tmp_path, 8)
    attempts = [
        outcome(0, sample=sample_of(soak_report(min_m=3.2, max_xt=1.1, failed=("separation",)))),
        outcome(1, sample=sample_of(soak_report(min_m=12.0, max_xt=0.9))),
        outcome(2, 1, exit_code=None, reason="timed out after 900 s (ended with SIGTERM)"),
        outcome(3, 1, exit_code=2, reason="exited 2: error: boom"),
        outcome(4, sample=sample_of(soak_report(min_m=9.5, max_xt=3.4, outside=0.02,
                                                failed=("inside_corridor", "data_lost")))),
        outcome(5, sample=sample_of(soak_report(min_m=6.1, max_xt=1.4,
                                                failed=("commands_lost",)))),
        outcome(6, sample=sample_of(soak_report(min_m=14.0, max_xt=0.6))),
        outcome(2, 2, exit_code=-9, reason="killed by SIGKILL"),
        outcome(3, 2, sample=sample_of(soak_report(min_m=8.0, max_xt=1.7))),
        outcome(7, sample=sample_of(soak_report(min_m=11.0, max_xt=1.2))),
    ]  # fmt: skip
    return c, results_of(attempts)


def test_violations_are_counted_with_their_exact_interval(mixed: tuple[Campaign, Results]) -> None:
    c, results = mixed
    v = build_report(c, results, CERT)["violations"]
    assert (v["runs"], v["of"]) == (2, 7)  # runs 0 and 4, of the 7 measured
    assert v["which"] == [0, 4]
    assert v["fraction"] == round(2 / 7, 4)
    assert v["interval"] == [round(x, 4) for x in rate_interval(2, 7)]
    assert (v["separation"], v["corridor"]) == (1, 1)
    # the failed run 2 counted as a violation: 3 of all 8
    assert v["interval_if_failed_runs_violated"] == [round(x, 4) for x in rate_interval(3, 8)]
    assert v["interval_if_failed_runs_violated"][1] > v["interval"][1]


def test_the_worst_runs_come_first_each_with_its_replay(mixed: tuple[Campaign, Results]) -> None:
    c, results = mixed
    report = build_report(c, results, CERT)
    worst = report["worst_separation"]
    assert [w["run"] for w in worst] == [0, 5, 3, 4, 7][:WORST]  # 3.2, 6.1, 8.0, 9.5, 11.0
    seps = [w["min_separation_m"] for w in worst]
    assert seps == sorted(seps)
    widest = report["worst_cross_track"]
    assert [w["run"] for w in widest] == [4, 3, 5, 7, 0]  # 3.4, 1.7, 1.4, 1.2, 1.1
    for w in worst + widest:
        spec = c.draw(w["run"])
        assert w["replay"] == spec.replay()
        assert w["seed"] == spec.seed and w["conditions"] == spec.options
    assert worst[0]["min_separation_pair"] == [2, 5] and worst[0]["violation"] is True
    assert report["min_separation_m"] == quantiles([3.2, 12.0, 9.5, 6.1, 14.0, 8.0, 11.0])
    assert report["max_cross_track_m"]["max"] == 3.4


def test_a_run_never_measured_is_listed_with_every_reason_and_fails_the_campaign(
    mixed: tuple[Campaign, Results],
) -> None:
    c, results = mixed
    report = build_report(c, results, CERT)
    assert report["runs"] == {"measured": 7, "failed": 1, "retried": 2, "attempts": 10}
    [failed] = report["failed_runs"]
    assert failed["run"] == 2 and failed["replay"] == c.draw(2).replay()
    assert [(a["number"], a["reason"]) for a in failed["attempts"]] == [
        (1, "timed out after 900 s (ended with SIGTERM)"),
        (2, "killed by SIGKILL"),
    ]
    assert [a["exit_code"] for a in failed["attempts"]] == [None, -9]
    assert report["passed"] is False
    text = render(report)
    assert "FAILED run 2 (seed" in text
    assert "attempt 1: timed out after 900 s" in text and "attempt 2: killed by SIGKILL" in text
    assert text.rstrip().endswith("verdict: FAIL (every run measured, none violating)")


def test_a_run_measured_at_its_retry_lists_both_attempts(mixed: tuple[Campaign, Results]) -> None:
    c, results = mixed
    rows = {r["run"]: r for r in build_report(c, results, CERT)["runs_detail"]}
    assert sorted(rows) == list(range(8))
    r3 = rows[3]
    assert r3["status"] == "measured"
    assert [(a["number"], a["reason"]) for a in r3["attempts"]] == [
        (1, "exited 2: error: boom"), (2, None)
    ]  # fmt: skip
    assert r3["workdir"] == "/tmp/c/runs/0003/attempt-2"  # the attempt that measured
    assert r3["min_separation_m"] == 8.0 and r3["replay"] == c.draw(3).replay()
    assert rows[2]["status"] == "failed" and "min_separation_m" not in rows[2]
    assert len(rows[1]["attempts"]) == 1


def test_the_soak_criteria_that_failed_are_counted(mixed: tuple[Campaign, Results]) -> None:
    c, results = mixed
    report = build_report(c, results, CERT)
    assert report["soak_criteria_failed"] == {
        "commands_lost": 1, "data_lost": 1, "inside_corridor": 1, "separation": 1
    }  # fmt: skip
    assert report["soaks_passed"] == 4  # runs 1, 3, 6, 7
    assert "soaks passing every criterion: 4 of 7" in render(report)
    assert report["certificate"] == {
        "certified_clearance_m": 13.5, "separation_m": 5, "corridor_m": 2
    }  # fmt: skip
    assert report["campaign"]["runs_per_hour"] == round(3600 * 8 / 360.0, 1)


def test_a_campaign_of_clean_runs_passes(tmp_path: Path) -> None:
    c = campaign(tmp_path, 4)
    clean = [outcome(i, sample=sample_of(soak_report(min_m=10.0 + i))) for i in range(4)]
    report = build_report(c, results_of(clean), CERT)
    assert report["passed"] is True
    assert report["violations"]["interval"] == [0.0, round(rate_interval(0, 4)[1], 4)]
    assert report["failed_runs"] == [] and report["runs"]["retried"] == 0
    assert "verdict: PASS" in render(report)
    # a criterion failed, but no violation: the campaign still passes (it measures the figures)
    one = [*clean[:3], outcome(3, sample=sample_of(soak_report(failed=("data_lost",))))]
    assert build_report(c, results_of(one), CERT)["passed"] is True
    # every measured run clean, but one never measured: no pass
    lost = [*clean[:3], outcome(3, reason="killed by SIGKILL", exit_code=-9)]
    assert build_report(c, results_of(lost), CERT)["passed"] is False
    # a run not in the results at all is not a pass either
    assert build_report(c, results_of(clean[:3]), CERT)["passed"] is False


def test_a_run_with_no_two_drones_airborne_together_is_reported_not_crashed(
    tmp_path: Path,
) -> None:
    # the soak says min_m None (no pair was ever airborne) and fails its separation criterion
    c = campaign(tmp_path, 3)
    attempts = [
        outcome(0, sample=sample_of(soak_report(min_m=None, failed=("separation",)))),
        outcome(1, sample=sample_of(soak_report(min_m=9.0))),
        outcome(2, sample=sample_of(soak_report(min_m=7.0))),
    ]
    report = build_report(c, results_of(attempts), CERT)
    assert report["violations"]["which"] == []  # nothing was breached ...
    assert report["violations"]["runs_without_two_airborne"] == 1  # ... and that is said
    assert report["soak_criteria_failed"] == {"separation": 1}
    assert report["min_separation_m"] == quantiles([9.0, 7.0])
    assert [w["run"] for w in report["worst_separation"]] == [2, 1]
    assert "1 runs never had two drones airborne at once" in render(report)


# --- the envelope ------------------------------------------------------------------------------


def _winds(c: Campaign) -> list[float]:
    return [float(c.draw(i).options["wind"]) for i in range(c.runs)]


def test_the_envelope_has_a_row_per_wind_with_its_runs_worst(tmp_path: Path) -> None:
    # winds drawn to 3 decimals in [0, 0.004]: five speeds, shared by the 20 runs
    c = campaign(tmp_path, 20, "wind = [0.0, 0.004]\ngust = [0.5, 1.5]\ngps_noise = [0.1, 0.45]\n")
    winds = _winds(c)
    assert len(set(winds)) < len(winds)  # some runs share a row (else this test says little)
    xt = {i: 0.5 + 0.1 * ((7 * i) % 20) for i in range(c.runs)}
    attempts = [
        outcome(
            i,
            sample=sample_of(soak_report(max_xt=xt[i], outside=0.001 * (i % 3), tracked=100.0 + i)),
        )
        for i in range(c.runs)
        if i != 4
    ] + [outcome(4)]  # fmt: skip  (run 4 never measured: not in the envelope)
    report = build_report(c, results_of(attempts), CERT)
    env = campaign_envelope(report)
    assert env is not None
    measured = [i for i in range(c.runs) if i != 4]
    assert [r.wind_mps for r in env.winds] == sorted({winds[i] for i in measured})
    for row in env.winds:
        runs = [i for i in measured if winds[i] == row.wind_mps]
        assert row.max_m == max(xt[i] for i in runs)
        assert row.p99_m == max(0.5 * xt[i] for i in runs)
        assert row.p999_m == max(0.8 * xt[i] for i in runs)
        assert row.seconds_tracked == round(sum(100.0 + i for i in runs), 1)
        want = sum(0.001 * (i % 3) * (100.0 + i) for i in runs) / sum(100.0 + i for i in runs)
        assert row.fraction_outside == pytest.approx(want)
    gusts = [float(c.draw(i).options["gust"]) for i in measured]
    assert env.gust_mps == max(gusts) and env.gps_noise_m == 0.45
    assert env.corridor_flown_m == 2.0 and env.mission == str(MISSION)
    assert load_envelope(write_envelope(env, tmp_path / "envelope.json")) == env


def test_runs_without_a_wind_fly_the_soaks_default(tmp_path: Path) -> None:
    c = campaign(tmp_path, 3, "kills = 0\n")
    attempts = [outcome(i, sample=sample_of(soak_report(max_xt=1.0 + i))) for i in range(3)]
    env = campaign_envelope(build_report(c, results_of(attempts), CERT))
    assert env is not None
    assert [(r.wind_mps, r.max_m) for r in env.winds] == [(WIND_MPS, 3.0)]
    assert env.gust_mps == GUST_MPS and env.gps_noise_m == GPS_NOISE_M[1]


def test_no_run_tracked_no_envelope(tmp_path: Path) -> None:
    c = campaign(tmp_path, 2)
    attempts = [outcome(0), outcome(1, sample=sample_of(soak_report(tracked=0.0)))]
    assert campaign_envelope(build_report(c, results_of(attempts), CERT)) is None


def test_the_corridor_check_refuses_what_the_campaign_flew_beyond(tmp_path: Path) -> None:
    c = campaign(tmp_path, 12)
    winds = _winds(c)
    worst = max(range(c.runs), key=lambda i: winds[i])  # the widest flight: the windiest run
    xt = {i: 1.0 + 0.05 * i for i in range(c.runs)}
    xt[worst] = 4.2
    attempts = [outcome(i, sample=sample_of(soak_report(max_xt=xt[i]))) for i in range(c.runs)]
    env = campaign_envelope(build_report(c, results_of(attempts), CERT))
    assert env is not None
    w = winds[worst]
    with pytest.raises(CorridorError, match="narrower than the flight measured"):
        check_corridor(4.0, w, env)  # the limit includes the run that flew 4.2 m off
    assert check_corridor(4.2, w, env) == 4.2
    below = max(x for x in winds if x < w)  # the limit excludes that run's wind
    rest = max(xt[i] for i in range(c.runs) if winds[i] <= below)
    assert check_corridor(4.0, below, env) == rest
    with pytest.raises(CorridorError, match="measured up to"):
        check_corridor(10.0, w + 0.5, env)  # beyond the windiest run: not measured


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    xt=st.lists(st.floats(0.0, 50.0, allow_nan=False), min_size=6, max_size=6),
    limits=st.lists(st.floats(0.0, 8.0), min_size=2, max_size=6),
)
def test_the_required_corridor_grows_with_the_wind_limit(
    tmp_path: Path, xt: list[float], limits: list[float]
) -> None:
    c = campaign(tmp_path, 6)
    winds = _winds(c)
    attempts = [outcome(i, sample=sample_of(soak_report(max_xt=xt[i]))) for i in range(6)]
    env = campaign_envelope(build_report(c, results_of(attempts), CERT))
    assert env is not None
    needed = []
    for limit in sorted(x for x in limits if min(winds) <= x <= max(winds)):
        got, _row = env.required_corridor(limit)
        assert got == max(xt[i] for i in range(6) if winds[i] <= limit + 1e-9)
        needed.append(got)
    assert needed == sorted(needed)


# --- plots -------------------------------------------------------------------------------------


def test_plots_are_two_pngs(mixed: tuple[Campaign, Results], tmp_path: Path) -> None:
    c, results = mixed
    paths = plot_campaign(build_report(c, results, CERT), tmp_path)
    assert [p.name for p in paths] == ["min_separation.png", "cross_track.png"]
    for p in paths:
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 5000


def test_no_run_measured_no_plots(tmp_path: Path) -> None:
    c = campaign(tmp_path, 2)
    report = build_report(c, results_of([outcome(0), outcome(1)]), CERT)
    assert plot_campaign(report, tmp_path) == []
    assert list(tmp_path.glob("*.png")) == []
    assert report["violations"]["of"] == 0 and report["violations"]["fraction"] is None
    assert report["violations"]["interval_if_failed_runs_violated"] == [
        round(x, 4) for x in rate_interval(2, 2)
    ]
    assert "FAILED run 0" in render(report) and "FAILED run 1" in render(report)


def test_the_report_is_json(mixed: tuple[Campaign, Results]) -> None:
    c, results = mixed
    report = build_report(c, results, CERT)
    again = json.loads(json.dumps(report, default=str))
    assert again["violations"] == report["violations"]


# --- progress ----------------------------------------------------------------------------------


def test_progress_has_no_eta_before_a_run_ends() -> None:
    p = Progress(total=10, started=100.0, running=4)
    assert p.eta_s(now=160.0) is None
    assert "ETA after the first run" in p.line(now=160.0)
    assert "0/10 done, 4 running, 0 failed" in p.line(now=160.0)


def test_progress_eta_is_the_rate_so_far() -> None:
    p = Progress(total=10, started=100.0, done=3, failed=1, running=4, retried=2)
    assert p.eta_s(now=220.0) == pytest.approx(120.0 / 4 * 6)  # 4 ended in 120 s, 6 left
    line = p.line(now=220.0)
    assert "3/10 done, 4 running, 1 failed (2 retried); ETA 3.0 min" in line
    assert replace(p, done=8).eta_s(now=220.0) == pytest.approx(120.0 / 9 * 1)


def test_progress_says_how_long_it_took_when_every_run_ended() -> None:
    p = Progress(total=5, started=100.0, done=4, failed=1)
    assert p.eta_s(now=190.0) == 0.0
    assert p.line(now=190.0).endswith("took 90 s")
    assert "ETA" not in p.line(now=190.0)
    assert Progress(total=5, started=0.0, done=5).line(now=3 * 3600.0).endswith("took 3.0 h")
