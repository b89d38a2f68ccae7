"""Benchmark: 100 drones in 25 cells flown under the stand-in (issue 15).

    .venv/bin/python bench/cells_flown.py [--minutes 15] [--speedup 5]

Runs ``ocu soak`` on ``configs/cells25.toml`` (25 cells of 4 drones, radial pads beside each
cell) with no faults: the stand-in, one agent process per drone and ``ocu serve``, every drone
launched. Reports the minimum 3-D separation flown (from the stand-in's true positions), the
worst revisit gap of each cell against its round, the cross-track figures, and the CPU the
whole stack took per drone (every process the soak started, from the kernel's accounting of
waited-for children) per simulated second.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "cells25.toml")
    ap.add_argument("--minutes", type=float, default=15.0, help="simulated minutes")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="cells-flown-") as tmp:
        work = Path(tmp)
        cpu0 = _children_cpu_s()
        run = subprocess.run(
            [str(Path(sys.executable).parent / "ocu"), "soak", "-c", str(args.config),
             "--workdir", str(work), "--minutes", str(args.minutes),
             "--speedup", str(args.speedup), "--seed", str(args.seed), "--spares", "0",
             "--kills", "0", "--link-cuts", "0", "--lossy-links", "0", "--ocu-kills", "0"],
            capture_output=True, text=True, check=False, cwd=REPO,
        )  # fmt: skip
        cpu_s = _children_cpu_s() - cpu0
        path = work / "soak-report.json"
        if not path.exists():
            sys.stderr.write(run.stdout[-3000:] + run.stderr[-3000:])
            raise SystemExit(f"the soak wrote no report (exit {run.returncode})")
        report: dict[str, Any] = json.loads(path.read_text())
    r, rev = report["run"], report["revisits"]
    round_s = float(rev["theory_round_s"])
    per_cell: dict[int, float] = {}  # (a cell whose fleet was never all up: not measured)
    cells: set[int] = set()
    for key, v in rev["per_vertex"].items():
        cell = int(key.split(":")[0])
        cells.add(cell)
        if (gap := v.get("worst_gap_full_fleet_s")) is not None:
            per_cell[cell] = max(per_cell.get(cell, 0.0), float(gap))
    worst_cell = max(per_cell.values(), default=0.0)
    out = {
        "drones": r["drones"], "cells": len(cells), "sim_s": r["sim_s"], "wall_s": r["wall_s"],
        "speedup_achieved": r["speedup_achieved"],
        "certified_clearance_m": report["plan"]["certified_clearance_m"],
        "min_separation_flown_m": report["separation"]["min_m"],
        "separation_m": report["plan"]["separation_m"],
        "pair_seconds_below_separation": report["separation"]["pair_seconds_below_separation"],
        "round_s": round_s,
        "worst_revisit_gap_per_cell_s": {str(c): per_cell.get(c) for c in sorted(cells)},
        "worst_cell_gap_over_round": round(worst_cell / round_s, 3) if round_s else None,
        "never_visited": rev["never_visited"],
        "max_cross_track_m": report["corridor"]["max_cross_track_m"],
        "seconds_outside_corridor": report["corridor"]["seconds_outside_corridor"],
        "cpu_s": round(cpu_s, 1),
        "cpu_ms_per_drone_per_sim_s": round(1000 * cpu_s / r["drones"] / r["sim_s"], 2),
        "soak_passed": report["passed"], "checks": report["checks"],
    }  # fmt: skip
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
