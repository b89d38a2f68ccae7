"""`ocu campaign` flown for real: short soaks on an embedded local Ray, killed and timed out."""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from ocu.campaign.attempt import PID_FILE
from ocu.safety.envelope import check_corridor, load_envelope

pytest.importorskip("ray")
ROOT = Path(__file__).resolve().parents[2]
OCU = str(Path(sys.executable).parent / "ocu")
MISSION = ROOT / "configs" / "example.toml"


def _campaign(tmp: Path, runs: int, soak: str, **campaign: object) -> Path:
    extra = "".join(f"{k} = {json.dumps(v)}\n" for k, v in campaign.items())
    path = tmp / "campaign.toml"
    path.write_text(
        f'[campaign]\nmission = "{MISSION}"\nruns = {runs}\nseed = 5\n{extra}\n[soak]\n{soak}',
        encoding="utf-8",
    )
    return path


SHORT = """minutes = 3
speedup = 20
wind = [0.0, 6.0]
gust = [0.5, 1.0]
kills = 0
ocu_kills = 0
link_cuts = [0, 1]
lossy_links = 0
launch = "random"
"""


def _start(spec: Path, workdir: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [OCU, "campaign", str(spec), "--workdir", str(workdir)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _finish(proc: subprocess.Popen[str], timeout: float = 900.0) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)  # the campaign ends Ray and every soak it started
        out, _ = proc.communicate(timeout=120)
        pytest.fail(f"the campaign did not end within {timeout:.0f} s:\n{out[-3000:]}")
    return out


def _report(workdir: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((workdir / "campaign-report.json").read_text())
    return data


def test_a_small_campaign_on_local_ray_reports_what_every_soak_measured(tmp_path: Path) -> None:
    wd = tmp_path / "out"
    proc = _start(_campaign(tmp_path, 4, SHORT), wd)
    out = _finish(proc)
    assert proc.returncode == 0, out[-3000:]
    report = _report(wd)
    assert report["runs"] == {"measured": 4, "failed": 0, "retried": 0, "attempts": 4}
    assert "runs: 4/4 done, 0 running, 0 failed" in out
    # every figure is the soak's own, read back from each run's soak report
    soaks = {}
    for row in report["runs_detail"]:
        soak = json.loads((Path(row["workdir"]) / "soak-report.json").read_text())
        assert soak["run"]["seed"] == row["seed"]
        assert row["min_separation_m"] == soak["separation"]["min_m"]
        assert row["max_cross_track_m"] == soak["corridor"]["max_cross_track_m"]
        soaks[row["run"]] = soak
    seps = [s["separation"]["min_m"] for s in soaks.values()]
    xts = [s["corridor"]["max_cross_track_m"] for s in soaks.values()]
    assert report["min_separation_m"]["min"] == pytest.approx(min(seps), abs=1e-3)
    assert report["max_cross_track_m"]["max"] == pytest.approx(max(xts), abs=1e-3)
    closest = report["worst_separation"][0]
    assert closest["min_separation_m"] == min(seps)
    assert f"--seed {closest['seed']}" in closest["replay"]
    assert report["violations"]["runs"] == 0 and report["violations"]["of"] == 4
    assert report["violations"]["interval"][0] == 0.0 < report["violations"]["interval"][1] < 1
    # two runs flew at once (2 CPUs): isolated stacks, both measured
    spans = sorted(
        (a["started"], a["started"] + a["wall_s"])
        for r in report["runs_detail"]
        for a in r["attempts"]
    )
    assert any(b[0] < a[1] for a, b in itertools.pairwise(spans)), spans
    for name in ("min_separation.png", "cross_track.png"):
        assert (wd / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    env = load_envelope(wd / "envelope.json")
    assert max(r.max_m for r in env.winds) == pytest.approx(max(xts), abs=1e-3)
    assert check_corridor(2.0, env.max_wind_mps, env) == pytest.approx(max(xts), abs=1e-3)
    assert len((wd / "attempts.jsonl").read_text().splitlines()) == 4


def _left_behind(attempt_dir: Path) -> list[str]:
    """Command lines of live processes that belong to ``attempt_dir`` (its soak's children)."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            text = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue  # ended while we looked
        if str(attempt_dir) in text:
            found.append(text[:200])
    return found


def _kill_when_flying(attempt_dir: Path, deadline: float) -> None:
    """SIGKILL the soak of ``attempt_dir`` once it flies (recording, its `ocu serve` up), then
    wait until nothing it started lives on (the kernel ends them: PDEATHSIG)."""
    while time.monotonic() < deadline:
        pid_file, truth = attempt_dir / PID_FILE, attempt_dir / "truth.f8"
        flying = truth.exists() and truth.stat().st_size > 0
        if pid_file.exists() and flying and (attempt_dir / "ocu.sqlite.token").exists():
            try:
                os.kill(int(pid_file.read_text()), signal.SIGKILL)
                break
            except (ValueError, ProcessLookupError):
                pass  # written but not yet filled, or just ended: look again
        time.sleep(0.1)
    else:
        pytest.fail(f"{attempt_dir} never flew")
    gone_by = time.monotonic() + 60.0
    while _left_behind(attempt_dir):
        if time.monotonic() > gone_by:
            pytest.fail(f"left behind by a killed soak: {_left_behind(attempt_dir)}")
        time.sleep(0.2)


def test_a_soak_killed_mid_way_is_retried_once_and_then_reported_failed(tmp_path: Path) -> None:
    """Run 0's first soak is killed mid-flight: its retry measures it. Run 1's soak is killed
    both times: it is reported failed, with both reasons and its replay command."""
    wd = tmp_path / "out"
    proc = _start(_campaign(tmp_path, 2, SHORT, retries=1), wd)
    deadline = time.monotonic() + 600
    try:
        for run, attempt in ((0, 1), (1, 1), (1, 2)):
            _kill_when_flying(wd / "runs" / f"{run:04d}" / f"attempt-{attempt}", deadline)
    finally:
        out = _finish(proc)
    assert proc.returncode == 1, out[-3000:]
    report = _report(wd)
    rows = {r["run"]: r for r in report["runs_detail"]}
    assert rows[0]["status"] == "measured"
    assert [a["reason"] for a in rows[0]["attempts"]] == ["killed by SIGKILL", None]
    assert rows[0]["workdir"].endswith("attempt-2")
    assert rows[1]["status"] == "failed"
    assert [a["reason"] for a in rows[1]["attempts"]] == ["killed by SIGKILL"] * 2
    assert report["runs"] == {"measured": 1, "failed": 1, "retried": 2, "attempts": 4}
    assert [f["run"] for f in report["failed_runs"]] == [1]
    assert report["failed_runs"][0]["replay"].startswith("ocu soak --config")
    assert not report["passed"]
    assert "run 0 attempt 1 failed (killed by SIGKILL): retrying" in out
    assert "FAILED run 1" in out and "verdict: FAIL" in out
    # the failed run counts against the rate when it is read the worst way
    worst = report["violations"]["interval_if_failed_runs_violated"]
    assert worst[1] > report["violations"]["interval"][1] or worst[0] > 0


def test_a_soak_past_its_time_is_ended_and_reported(tmp_path: Path) -> None:
    wd = tmp_path / "out"
    proc = _start(_campaign(tmp_path, 1, SHORT, retries=1, timeout_s=4), wd)
    out = _finish(proc)
    assert proc.returncode == 1, out[-3000:]
    (row,) = _report(wd)["runs_detail"]
    assert row["status"] == "failed"
    assert [a["reason"] for a in row["attempts"]] == [
        "timed out after 4 s (ended with SIGTERM)"
    ] * 2
    for a in row["attempts"]:
        assert a["exit_code"] is None and a["wall_s"] < 4 + 25
        assert not (Path(a["workdir"]) / PID_FILE).exists()
