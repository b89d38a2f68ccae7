"""Campaign throughput: the same soaks one after another, on the embedded local Ray, and on a
cluster started with `ray start` (issue 18).

    .venv/bin/python bench/campaign.py --runs 8 --minutes 5 [--modes embedded,cluster,one]

The campaign file (default configs/campaign.toml) is rewritten with --runs and --minutes; run i
is the same draw in every mode. "Sequential" runs each run's `ocu soak` command (the report's
replay command) directly, one after another, nothing else running; "campaign" is the whole
`ocu campaign` command (Ray's start and end, the report, plots and envelope included). The
throughput figure is sequential wall time / campaign wall time (>= 0.9 is the target).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ocu.campaign.cluster import LocalCluster  # noqa: E402
from ocu.campaign.spec import load_campaign  # noqa: E402
from ocu.soak.service import free_tcp_port  # noqa: E402

OCU = str(Path(sys.executable).parent / "ocu")


def _toml(data: dict[str, Any]) -> str:
    lines = []
    for table, values in data.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def write_campaign(src: Path, dest: Path, runs: int, minutes: float) -> Path:
    data = tomllib.loads(src.read_text(encoding="utf-8"))
    mission = Path(data["campaign"]["mission"])
    data["campaign"]["mission"] = str(mission if mission.is_absolute() else src.parent / mission)
    data["campaign"]["runs"] = runs
    data.setdefault("soak", {})["minutes"] = minutes
    dest.write_text(_toml(data), encoding="utf-8")
    return dest


def sequential(spec: Path, workdir: Path) -> tuple[float, list[float], int]:
    """Every run's soak, one after another: total wall, per run, runs that gave a report."""
    campaign = load_campaign(spec)
    walls, reports = [], 0
    start = time.monotonic()
    for i in range(campaign.runs):
        wd = workdir / f"run-{i}"
        t = time.monotonic()
        subprocess.run([OCU, *campaign.draw(i).soak_args(wd)], capture_output=True, check=False)
        walls.append(time.monotonic() - t)
        reports += (wd / "soak-report.json").exists()
    return time.monotonic() - start, walls, reports


def campaign_run(spec: Path, workdir: Path, more: list[str]) -> tuple[float, dict[str, Any]]:
    args = [OCU, "campaign", str(spec), "--workdir", str(workdir), *more]
    t = time.monotonic()
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    wall = time.monotonic() - t
    path = workdir / "campaign-report.json"
    if not path.exists():
        raise SystemExit(
            f"the campaign wrote no report:\n{done.stdout[-2000:]}{done.stderr[-2000:]}"
        )
    report: dict[str, Any] = json.loads(path.read_text())
    return wall, report


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--campaign", type=Path, default=ROOT / "configs" / "campaign.toml")
    p.add_argument("--runs", type=int, default=8)
    p.add_argument("--minutes", type=float, default=5.0)
    p.add_argument(
        "--modes", default="embedded",
        help="comma-separated: embedded (local Ray, all cores), cluster (a `ray start` cluster "
        "of 2 CPUs, started first), one (local Ray, --workers 1: Ray's own overhead)",
    )  # fmt: skip
    p.add_argument("--skip-sequential", action="store_true")
    a = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        t = Path(tmp)
        spec = write_campaign(a.campaign, t / "campaign.toml", a.runs, a.minutes)
        print(f"{a.runs} soaks of {a.minutes:g} simulated minutes ({a.campaign.name} ranges)")
        seq = None
        if not a.skip_sequential:
            seq, walls, reports = sequential(spec, t / "seq")
            med = statistics.median(walls)
            print(f"sequential: {seq:.1f} s ({reports}/{a.runs} reports; per run median "
                  f"{med:.1f} s, {min(walls):.1f}-{max(walls):.1f})")  # fmt: skip
        names = {
            "embedded": "embedded local Ray",
            "cluster": "`ray start` cluster (2 CPUs)",
            "one": "embedded local Ray, --workers 1",
        }
        modes = [m.strip() for m in a.modes.split(",")]
        if unknown := [m for m in modes if m not in names]:
            raise SystemExit(f"--modes: unknown {unknown}; choose from {list(names)}")
        seeds = None
        for i, mode in enumerate(modes):
            name, wd = names[mode], t / f"mode-{i}"
            if mode == "cluster":  # started by hand, before the campaign; stopped after it
                with LocalCluster(free_tcp_port(), cpus=2, log=t / "ray.log") as cluster:
                    wall, report = campaign_run(spec, wd, ["--address", cluster.address])
            else:
                wall, report = campaign_run(spec, wd, ["--workers", "1"] if mode == "one" else [])
            runs = report["runs"]
            drawn = [r["seed"] for r in report["runs_detail"]]
            same = seeds is None or drawn == seeds
            seeds = drawn
            ratio = f", throughput {seq / wall:.2f} x sequential" if seq else ""
            print(f"{name}: {wall:.1f} s ({runs['measured']} measured, {runs['failed']} "
                  f"failed, {runs['retried']} retried; {report['campaign']['runs_at_once']} "
                  f"at once; same draws: {same}){ratio}")  # fmt: skip


if __name__ == "__main__":
    main()
