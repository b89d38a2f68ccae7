"""One attempt at one run: ``ocu soak`` as a child process in its own work directory.

This is what a Ray worker executes (:mod:`ocu.campaign.engine`); it needs nothing of Ray. The
soak is a process of its own (with sitl, its agents and ``ocu serve`` under it, on a port block
of its own: :mod:`ocu.ports`), so a run cannot disturb another beside it, and it is bounded: past
``timeout_s`` it is sent SIGTERM (it then ends every process it started), and SIGKILL if it has
not ended 20 s later. The soak dies with the worker that started it (a cancelled task, a lost
node). The outcome is a small :class:`Outcome`: the figures the campaign aggregates, or why there
are none.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from ocu.demo import die_with_parent

OCU = str(Path(sys.executable).parent / "ocu")
TERM_GRACE_S = 20.0  #: after SIGTERM on timeout, before SIGKILL
PID_FILE = "soak.pid"  #: the soak's PID, in the attempt's directory while it runs
OUTPUT = "soak.out"  #: its stdout and stderr


@dataclass(frozen=True)
class Attempt:
    run: int
    number: int  #: 1 = the first; 2 = the retry
    args: tuple[str, ...]  #: ``ocu soak`` arguments, its ``--workdir`` included
    workdir: str
    timeout_s: float


@dataclass(frozen=True)
class Outcome:
    """How an attempt ended. ``sample`` is None when it produced no report."""

    run: int
    number: int
    workdir: str
    host: str
    started: float  #: epoch seconds (the runs of one host overlap when they ran at once)
    wall_s: float
    exit_code: int | None  #: None: it did not end by itself (timed out)
    reason: str | None  #: why there is no sample
    sample: dict[str, Any] | None

    @property
    def measured(self) -> bool:
        return self.sample is not None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def sample_of(report: dict[str, Any]) -> dict[str, Any]:
    """The figures a campaign keeps of one soak report."""
    sep, cor, run, plan = report["separation"], report["corridor"], report["run"], report["plan"]
    checks: dict[str, bool] = report["checks"]
    return {
        "min_separation_m": sep["min_m"],
        "min_separation_pair": sep.get("pair_sysids"),
        "min_separation_at_s": sep.get("at_sim_s"),
        "pair_seconds_below_separation": sep.get("pair_seconds_below_separation"),
        "max_cross_track_m": cor["max_cross_track_m"],
        "p99_cross_track_m": cor["p99_cross_track_m"],
        "p999_cross_track_m": cor["p999_cross_track_m"],
        "fraction_outside_corridor": cor["fraction_outside_corridor"],
        "seconds_tracked": cor["seconds_tracked"],
        # a breach, as flown: two airborne drones closer than the separation, or the soak's
        # corridor criterion failed (a run with no two drones airborne at once breaches nothing)
        "separation_breached": sep["min_m"] is not None and sep["min_m"] < plan["separation_m"],
        "corridor_breached": not checks["inside_corridor"],
        "violation": (sep["min_m"] is not None and sep["min_m"] < plan["separation_m"])
        or not checks["inside_corridor"],
        "failed_checks": sorted(k for k, ok in checks.items() if not ok),
        "passed": bool(report["passed"]),
        "sim_s": run["sim_s"],
        "speedup_achieved": run["speedup_achieved"],
        "certified_clearance_m": plan["certified_clearance_m"],
        "separation_m": plan["separation_m"],
        "corridor_m": plan["corridor_m"],
    }


def _tail(path: Path, lines: int = 3) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " / ".join(text[-lines:])[-400:]


def fly(attempt: Attempt) -> Outcome:
    """Run the soak to its end (or its timeout) and say what came of it."""
    wd = Path(attempt.workdir)
    wd.mkdir(parents=True, exist_ok=True)
    report_path = wd / "soak-report.json"
    report_path.unlink(missing_ok=True)  # a report left by an earlier attempt is not this one's
    started, epoch = time.monotonic(), time.time()
    timed_out, ended_by = False, "SIGTERM"
    with (wd / OUTPUT).open("wb") as out:
        proc = subprocess.Popen(
            [OCU, *attempt.args], stdout=out, stderr=subprocess.STDOUT, cwd=wd,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=die_with_parent,
        )  # fmt: skip
        (wd / PID_FILE).write_text(f"{proc.pid}\n", encoding="utf-8")
        try:
            code: int | None = proc.wait(timeout=attempt.timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
            proc.send_signal(signal.SIGTERM)  # the soak ends what it started, then exits
            try:
                proc.wait(timeout=TERM_GRACE_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                ended_by = f"SIGKILL, {TERM_GRACE_S:g} s after SIGTERM"
            code = None
    (wd / PID_FILE).unlink(missing_ok=True)
    wall = round(time.monotonic() - started, 2)
    sample, reason = None, None
    if timed_out:
        reason = f"timed out after {attempt.timeout_s:g} s (ended with {ended_by})"
    elif code is not None and code < 0:
        reason = f"killed by {signal.Signals(-code).name}"
    elif code not in (0, 1):  # 1 is a soak that flew and failed a criterion: a sample
        reason = f"exited {code}: {_tail(wd / OUTPUT)}"
    else:
        try:
            sample = sample_of(json.loads(report_path.read_text(encoding="utf-8")))
        except (OSError, ValueError, KeyError) as exc:
            reason = f"exited {code} without a readable report ({exc})"
    return Outcome(
        run=attempt.run, number=attempt.number, workdir=str(wd), host=socket.gethostname(),
        started=epoch, wall_s=wall, exit_code=code, reason=reason, sample=sample,
    )  # fmt: skip
