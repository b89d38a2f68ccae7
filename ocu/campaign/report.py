"""The campaign report: the distribution the runs measured, against the certificate.

Per run it keeps the soak's minimum 3-D separation between airborne drones and its largest
cross-track excursion from the planned legs; over the campaign: their quantiles, the worst runs
(each with the exact ``ocu soak`` command that flies it again), the fraction of runs with a
*violation* (two drones closer than the separation, or a flight outside the corridor by the
soak's own criterion) with its exact 95 % interval, the soak criteria that failed and how often,
and every run that produced no report, with why. Runs that failed are never left out: they are
listed, and the interval is also given as if each of them had violated.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ocu.campaign.attempt import Outcome
from ocu.campaign.engine import Results
from ocu.campaign.spec import Campaign
from ocu.campaign.stats import CONFIDENCE, quantiles, rate_interval

WORST = 5  #: worst runs listed per figure


@dataclass(frozen=True)
class Certificate:
    """The plan's figures the flight is measured against."""

    clearance_m: float  #: the certificate's computed minimum clearance between legs
    separation_m: float
    corridor_m: float

    @classmethod
    def of(cls, campaign: Campaign) -> Certificate:
        from ocu.config import load_mission
        from ocu.planning.plan import build_plan
        from ocu.safety.clearance import Clearance

        plan = build_plan(load_mission(campaign.mission))
        cfg = plan.config
        return cls(Clearance.build(plan).report().min_m, cfg.separation_m, cfg.corridor_m)


def _run_row(
    campaign: Campaign, run: int, attempts: list[Outcome], last: Outcome
) -> dict[str, Any]:
    spec = campaign.draw(run)
    return {
        "run": run,
        "seed": spec.seed,
        "conditions": spec.options,
        "replay": spec.replay(),
        "status": "measured" if last.measured else "failed",
        "attempts": [
            {
                "number": a.number,
                "reason": a.reason,
                "started": a.started,
                "wall_s": a.wall_s,
                "host": a.host,
                "exit_code": a.exit_code,
                "workdir": a.workdir,
            }
            for a in attempts
        ],
        "workdir": last.workdir,
        **(last.sample or {}),
    }


def build_report(campaign: Campaign, results: Results, cert: Certificate) -> dict[str, Any]:
    by_run: dict[int, list[Outcome]] = {}
    for a in results.attempts:
        by_run.setdefault(a.run, []).append(a)
    rows = [
        _run_row(campaign, r, by_run.get(r, []), results.final[r]) for r in sorted(results.final)
    ]
    measured = [r for r in rows if r["status"] == "measured"]
    failed = [r for r in rows if r["status"] == "failed"]
    # a soak in which no two drones were ever airborne together has no minimum (None): no
    # close approach, and no breach (its soak criterion fails: it measured nothing)
    seps = [float(r["min_separation_m"]) for r in measured if r["min_separation_m"] is not None]
    xts = [float(r["max_cross_track_m"]) for r in measured]
    bad = [r for r in measured if r["violation"]]
    closest = sorted(
        (r for r in measured if r["min_separation_m"] is not None),
        key=lambda r: float(r["min_separation_m"]),
    )
    widest = sorted(measured, key=lambda r: -float(r["max_cross_track_m"]))
    n, x = len(measured), len(bad)
    interval = rate_interval(x, n) if n else (0.0, 1.0)
    worst_case = rate_interval(x + len(failed), len(rows)) if rows else (0.0, 1.0)

    def brief(r: dict[str, Any]) -> dict[str, Any]:
        keep = ("run", "seed", "min_separation_m", "min_separation_pair", "min_separation_at_s",
                "max_cross_track_m", "p999_cross_track_m", "violation", "conditions", "replay",
                "workdir")  # fmt: skip
        return {k: r.get(k) for k in keep}

    return {
        "campaign": {
            "file": str(campaign.path),
            "mission": str(campaign.mission),
            "runs": campaign.runs,
            "seed": campaign.seed,
            "retries": campaign.retries,
            "timeout_s": campaign.timeout_s,
            "cpus_per_run": campaign.cpus_per_run,
            "engine": results.engine,
            "runs_at_once": results.workers,
            "wall_s": results.wall_s,
            "runs_per_hour": round(3600.0 * len(rows) / results.wall_s, 1)
            if results.wall_s
            else None,
        },
        "certificate": {
            "certified_clearance_m": round(cert.clearance_m, 3),
            "separation_m": cert.separation_m,
            "corridor_m": cert.corridor_m,
        },
        "runs": {
            "measured": n,
            "failed": len(failed),
            "retried": sum(1 for r in rows if len(r["attempts"]) > 1),
            "attempts": len(results.attempts),
        },
        # below the asked speedup, the machine was short of CPU for this many runs at once
        "speedup_achieved": quantiles([float(r["speedup_achieved"]) for r in measured]),
        "min_separation_m": quantiles(seps),
        "max_cross_track_m": quantiles(xts),
        "worst_separation": [brief(r) for r in closest[:WORST]],
        "worst_cross_track": [brief(r) for r in widest[:WORST]],
        "violations": {
            "runs": x,
            "of": n,
            "fraction": round(x / n, 4) if n else None,
            "confidence": CONFIDENCE,
            "interval": [round(v, 4) for v in interval],
            "interval_if_failed_runs_violated": [round(v, 4) for v in worst_case],
            "separation": sum(1 for r in measured if r["separation_breached"]),
            "corridor": sum(1 for r in measured if r["corridor_breached"]),
            "runs_without_two_airborne": sum(1 for r in measured if r["min_separation_m"] is None),
            "which": [r["run"] for r in bad],
        },
        "soak_criteria_failed": dict(
            sorted(Counter(c for r in measured for c in r["failed_checks"]).items())
        ),
        "soaks_passed": sum(1 for r in measured if r["passed"]),
        "failed_runs": [
            {"run": r["run"], "seed": r["seed"], "replay": r["replay"], "attempts": r["attempts"]}
            for r in failed
        ],
        "runs_detail": rows,
        "passed": not failed and not bad and n == campaign.runs,
    }  # fmt: skip


def render(report: dict[str, Any]) -> str:
    """The report as text an operator reads."""
    c, cert, runs = report["campaign"], report["certificate"], report["runs"]
    s, xt, v = report["min_separation_m"], report["max_cross_track_m"], report["violations"]
    lines = [
        f"campaign: {c['runs']} soaks of {c['mission']} (seed {c['seed']}) on {c['engine']}, "
        f"{c['runs_at_once']} at once, in {c['wall_s']:.0f} s ({c['runs_per_hour']} runs/h); "
        f"{runs['measured']} measured, {runs['failed']} failed, {runs['retried']} retried",
        f"certificate: clearance {cert['certified_clearance_m']} m between legs; separation "
        f"{cert['separation_m']} m; corridor {cert['corridor_m']} m",
    ]
    sp = report.get("speedup_achieved")
    if sp:
        lines.append(
            f"soaks flew at x{sp['min']}..x{sp['max']} (median x{sp['p50']}) of the speedup asked"
        )
    if s:
        lines.append(
            f"min separation flown per run: min {s['min']} m, p1 {s['p1']}, p5 {s['p5']}, "
            f"median {s['p50']}, max {s['max']} m"
        )
        lines.append(
            f"max cross-track per run: median {xt['p50']} m, p95 {xt['p95']}, p99 {xt['p99']}, "
            f"max {xt['max']} m (corridor {cert['corridor_m']} m)"
        )
    if v["of"]:
        lo, hi = v["interval"]
        lines.append(
            f"runs with a violation: {v['runs']} of {v['of']} ({100 * v['fraction']:.1f} %; "
            f"{100 * v['confidence']:.0f} % interval {100 * lo:.2f}..{100 * hi:.2f} %): "
            f"separation {v['separation']}, corridor {v['corridor']}"
            + (
                f"; {v['runs_without_two_airborne']} runs never had two drones airborne at once"
                if v["runs_without_two_airborne"]
                else ""
            )
        )
    crit = report["soak_criteria_failed"]
    lines.append(
        f"soaks passing every criterion: {report['soaks_passed']} of {runs['measured']}"
        + ("; failed: " + ", ".join(f"{k} x{n}" for k, n in crit.items()) if crit else "")
    )
    for w in report["worst_separation"][:3]:
        lines.append(
            f"  closest: run {w['run']} {w['min_separation_m']} m (sysids "
            f"{w['min_separation_pair']} at {w['min_separation_at_s']} s): {w['replay']}"
        )
    for w in report["worst_cross_track"][:3]:
        lines.append(f"  widest: run {w['run']} {w['max_cross_track_m']} m: {w['replay']}")
    for f in report["failed_runs"]:
        why = "; ".join(f"attempt {a['number']}: {a['reason']}" for a in f["attempts"])
        lines.append(f"  FAILED run {f['run']} (seed {f['seed']}): {why}. Replay: {f['replay']}")
    for k in ("plots", "envelope"):
        if report.get(k):
            lines.append(f"{k}: {report[k]}")
    lines.append(
        f"verdict: {'PASS' if report['passed'] else 'FAIL'} (every run measured, none violating)"
    )
    return "\n".join(lines)


def write(report: dict[str, Any], workdir: Path) -> Path:
    import json

    path = workdir / "campaign-report.json"
    path.write_text(json.dumps(report, indent=1, default=str) + "\n", encoding="utf-8")
    return path
