"""The soak report: every figure computed from the recording and the journal, and a verdict.

Criteria (the paper's promise and the OCU's): every drone launched and flew; every planned
fault happened; no two airborne drones ever closer than the configured separation; every vertex
visited, and still visited in the round after each loss wherever one of its two drones flew
(with both down, lost or recharging, the method itself leaves it: reported apart); every loss
replaced while spares last; no command the OCU accepted without its effect; nothing the OCU ever
reported missing from its database after a crash, which stays sound; every restarted OCU knows
every flying drone again within 5 s of its API answering; and the flight stays inside the
corridor the certificate assumed: at most 0.1 % of the tracked time outside it, and no
excursion beyond it by more than the GPS error (3 sigma) the airframe was given.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ocu.planning.waypoint_table import waypoint_table
from ocu.safety.clearance import Clearance
from ocu.safety.route import Routes
from ocu.soak.corridor import cross_track, read_legs
from ocu.soak.harness import Soak, SoakOptions
from ocu.soak.journal import Journal
from ocu.soak.revisit import coverage_after_loss, revisit_gaps, steady_gaps, visit_times
from ocu.soak.separation import min_separation
from ocu.soak.truth import load_truth

RECOVERY_LIMIT_S = 5.0  #: from the restarted OCU's API answering (Python start-up excluded)


def build_report(soak: Soak, journal: Journal) -> dict[str, Any]:
    o, plan = soak.opts, soak.plan
    cfg = plan.config
    truth = load_truth(soak.record_path, plan.frame)
    sep = min_separation(truth, cfg.separation_m)
    legs = {s: read_legs(o.workdir / f"agent_{s}.flight.jsonl") for s in truth.sysids}
    sigma = {g + 1: float(str(a["gps_noise_m"])) for g, a in enumerate(soak.airframes)}
    cells = [Routes.of(plan, c.index) for c in plan.cells]
    # an airframe flies the table of the last drone the OCU had it fly (a spare swapped in, or
    # one that replaced a loss); every drone of a cell shares the cell's routes
    flies = soak.flew | {r["sysid"]: r["drone"] for r in journal.replacements}
    routes = {s: cells[plan.cell_of(d)[0].index] for s, d in flies.items()}
    # ... but each leg is judged on the table its agent says it flew (by the table's CRC)
    by_table = {waypoint_table(plan, c.index).crc: cells[c.index] for c in plan.cells}
    corridor = cross_track(truth, routes, legs, cfg.corridor_m, sigma, by_table)
    radius = 5.0
    visits = visit_times(truth, plan, radius_m=radius)
    revisits = revisit_gaps(
        visits, truth, drones=plan.drones, round_s=soak.round_s,
        staggered_s=soak.schedule.worst_revisit_s, radius_m=radius,
    )  # fmt: skip
    steady_from = soak.t0 + max(s.cycle_start_s for s in soak.schedule.slots) + soak.round_s
    steady = steady_gaps(
        visits, truth, drones=plan.drones, from_s=steady_from, until_s=soak.t0 + journal.sim_s,
        round_s=soak.round_s,
    )  # fmt: skip
    # the advisor's figure for the spares the rotation kept (each replacement took one)
    rotating = max(0, o.spares - len(journal.replacements))
    predicted = soak.advice(rotating).outcome(rotating)
    after_loss = [
        coverage_after_loss(plan, soak.round_s, journal.replacements, truth, visits, loss)
        for loss in journal.losses
    ]
    accepted = [c for c in journal.commands if c["status"] == 200]
    lost_cmds = [c for c in accepted if c["effect"] not in ("airborne", "airframe lost first")]
    launches = [c for c in accepted if c["kind"] == "launch"]
    skipped = [a for a in journal.actions if a.get("skipped")]
    recoveries = [r["recovered_after_api_s"] for r in journal.restarts]
    certificate = Clearance.build(plan).report()
    integrity = [journal.final_integrity, *(r["integrity"] for r in journal.restarts)]
    checks = {
        "every_drone_launched": len({c["drone"] for c in launches if c["effect"] == "airborne"})
        == plan.drones,
        "faults_performed": not skipped,
        "separation": sep.pairs_checked > 0 and sep.min_m >= cfg.separation_m,
        "inside_corridor": corridor.inside(),
        "every_vertex_visited": not revisits.never_visited,
        "coverage_after_loss": all(not a["missed_while_a_visitor_flew"] for a in after_loss),
        "losses_replaced": len(journal.replacements) == min(len(journal.losses), o.spares),
        "commands_lost": not lost_cmds,
        "data_lost": not journal.missing_events and not journal.changed_events
        and all(v == "ok" for v in integrity),
        "recovery_within_5s": all(r is not None and r <= RECOVERY_LIMIT_S for r in recoveries),
    }  # fmt: skip
    return {
        "run": {
            "mission": str(o.mission_path),
            "drones": plan.drones,
            "spares": o.spares,
            "seed": o.seed,
            "sim_s": round(journal.sim_s, 1),
            "wall_s": round(journal.wall_s, 1),
            "speedup_asked": o.speedup,
            "speedup_achieved": round(journal.sim_s / journal.wall_s, 2) if journal.wall_s else 0,
            "samples": truth.samples,
            "airframes": len(truth.sysids),
            "signed": o.signing,
        },
        "plan": {
            "certified_clearance_m": round(certificate.min_m, 3),
            "separation_m": cfg.separation_m,
            "corridor_m": cfg.corridor_m,
            "round_s": round(soak.round_s, 1),
        },
        "separation": sep.as_dict(),
        "corridor": corridor.as_dict(),
        "revisits": revisits.as_dict(),
        "rotation": {
            "launch": o.launch,
            "charge_s": cfg.airframe.charge_s,
            "steady": steady.as_dict(),
            "spares_rotating": rotating,
            "predicted_worst_gap_s": None if predicted is None else round(predicted.worst_gap_s, 1),
            "predicted_over_round": None
            if predicted is None
            else round(predicted.worst_gap_s / soak.round_s, 3),
            "measured_over_predicted": None
            if predicted is None or not predicted.worst_gap_s
            else round(steady.worst_s / predicted.worst_gap_s, 3),
            # (None: the whole fleet was never airborne through a gap; in a rotation the
            # pattern's drones land at their slots, the first of them at their first pass)
            "full_fleet_over_staggered_theory": None
            if revisits.worst_full_fleet_s is None or not soak.schedule.worst_revisit_s
            else round(revisits.worst_full_fleet_s / soak.schedule.worst_revisit_s, 3),
            "swaps": journal.swaps,
            "staggered": journal.staggered,
            "refused_airframes": journal.refused,
        },
        "coverage_after_loss": after_loss,
        "commands": {
            "issued": len(journal.commands),
            "issued_list": journal.commands,
            "accepted": len(accepted),
            "lost": lost_cmds,
            "refused": [c for c in journal.commands if c["status"] != 200],
            "calls_meeting_a_dead_ocu": journal.unreachable,
        },
        "replacements": journal.replacements,
        "ocu_restarts": journal.restarts,
        "database": {
            "events_seen": len(journal.events),
            "missing_events": journal.missing_events,
            "changed_events": journal.changed_events,
            "final_integrity": journal.final_integrity,
        },
        "faults": journal.actions,
        "checks": checks,
        "passed": all(checks.values()),
    }


def render(report: dict[str, Any]) -> str:
    """The report as text an operator reads."""
    r, p, s, c = report["run"], report["plan"], report["separation"], report["corridor"]
    v, cmd, db = report["revisits"], report["commands"], report["database"]
    lines = [
        f"soak: {r['drones']} drones + {r['spares']} spares, {r['sim_s']:.0f} s simulated in "
        f"{r['wall_s']:.0f} s (x{r['speedup_achieved']}), seed {r['seed']}, "
        f"{'signed' if r['signed'] else 'unsigned'} links",
        f"plan: certified clearance {p['certified_clearance_m']} m, separation "
        f"{p['separation_m']} m, corridor {p['corridor_m']} m, round {p['round_s']} s",
        f"min separation flown: {s['min_m']} m (sysids {s['pair_sysids']} at "
        f"{s['at_sim_s']} s, altitudes {s['altitudes_m']} m); pair-seconds below "
        f"{s['separation_m']} m: {s['pair_seconds_below_separation']}",
        f"cross-track: max {c['max_cross_track_m']} m, p99 {c['p99_cross_track_m']} m, p99.9 "
        f"{c['p999_cross_track_m']} m; "
        f"{c['seconds_outside_corridor']} s outside the {c['corridor_m']} m corridor "
        f"({100 * c['fraction_outside_corridor']:.3f} % of {c['seconds_tracked']} s tracked); "
        f"{c['seconds_without_planned_path']} s without a planned path",
        f"revisits: worst gap {v['worst_gap_s']} s (with the whole fleet up "
        + (
            "not measured: it was never airborne all at once through a gap"
            if v["worst_gap_full_fleet_s"] is None
            else f"{v['worst_gap_full_fleet_s']} s = {v['worst_full_fleet_over_round']} x the round"
        )
        + f"; round {v['theory_round_s']} s, staggered theory {v['theory_staggered_worst_s']} s); "
        f"never visited: {v['never_visited'] or 'none'}",
    ]
    rot = report.get("rotation")
    if rot is not None:
        st = rot["steady"]
        lines.append(
            f"rotation ({rot['launch']} launch, charge {rot['charge_s']:g} s): from "
            f"{st['from_sim_s']:.0f} s worst gap {st['worst_gap_s']} s = {st['worst_over_round']} "
            f"x the round at {st['worst_vertex']} (advisor predicted {rot['predicted_worst_gap_s']}"
            f" s; {st['worst_over_flown_round']} x the round flown, {st['flown_round_s']} s), "
            f"rounds unvisited {st['rounds_unvisited']}; whole fleet up: "
            + (
                "not measured (the pattern's drones land at their slots)"
                if rot["full_fleet_over_staggered_theory"] is None
                else f"{rot['full_fleet_over_staggered_theory']} x the staggered theory"
            )
            + "; "
            f"{rot['swaps']} swaps, {rot['staggered']} stagger landings, refused airframes "
            f"{rot['refused_airframes'] or 'none'}"
        )
    for a in report["coverage_after_loss"]:
        judged = "" if a["judged"] else " (the run ended inside that round)"
        lines.append(
            f"loss of drone {a['drone']} (airframe {a['sysid']}) at {a['sim_s']:.0f} s: in the "
            f"next {a['window_s']} s unvisited while one of its drones flew: "
            f"{a['missed_while_a_visitor_flew'] or 'none'}; with both its drones down "
            f"(lost or recharging): {a['missed_with_both_visitors_down'] or 'none'}{judged}"
        )
    for rp in report["replacements"]:
        lines.append(
            f"drone {rp['drone']} replaced by spare airframe {rp['sysid']} at {rp['sim_s']:.0f} s"
        )
    lines.append(
        f"commands: {cmd['issued']} issued, {cmd['accepted']} accepted, {len(cmd['lost'])} lost, "
        f"{len(cmd['refused'])} refused; {cmd['calls_meeting_a_dead_ocu']} calls met a dead OCU"
    )
    for rs in report["ocu_restarts"]:
        lines.append(
            f"OCU SIGKILL at {rs['sim_s']} s: down {rs['down_wall_s']} s, database "
            f"{rs['integrity']}; API up {rs['api_after_s']} s after the restart, every flying "
            f"drone known again {rs['recovered_after_api_s']} s later "
            f"({rs['recovered_after_restart_s']} s after the restart)"
        )
    lines.append(
        f"database: {db['events_seen']} events seen, {len(db['missing_events'])} missing, "
        f"{len(db['changed_events'])} changed, final integrity {db['final_integrity']}"
    )
    verdict = ", ".join(f"{k} {'ok' if ok else 'FAILED'}" for k, ok in report["checks"].items())
    lines.append(f"verdict: {'PASS' if report['passed'] else 'FAIL'} ({verdict})")
    return "\n".join(lines)


def run_soak(opts: SoakOptions) -> dict[str, Any]:
    """Fly a soak, end every process it started, and report (also written to the workdir)."""
    soak = Soak(opts)
    try:
        soak.start()
        journal = soak.run()
    finally:
        soak.stop()
    report = build_report(soak, journal)
    write_report(report, opts.workdir)
    return report


def write_report(report: dict[str, Any], workdir: Path) -> Path:
    import json

    path = workdir / "soak-report.json"
    path.write_text(json.dumps(report, indent=1, default=str), encoding="utf-8")
    return path
