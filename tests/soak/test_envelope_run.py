"""``ocu envelope`` end to end: the mission's drones flown for real (sitl + agents + ``ocu serve``)
in a steady wind, the envelope file written from the ground-truth recording, and ``ocu plan``
holding the corridor to it."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from ocu.safety.envelope import load_envelope
from ocu.soak.service import OCU

TRIO = Path(__file__).resolve().parents[2] / "configs" / "trio.toml"


def _ocu(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [OCU, *args], capture_output=True, text=True, timeout=400, cwd=cwd, check=False
    )


def test_envelope_is_flown_written_and_holds_the_plan_to_it(tmp_path: Path) -> None:
    out = tmp_path / "envelope.json"
    flown = _ocu(
        "envelope", "-c", str(TRIO), "--wind-max", "3", "--wind-step", "3", "--rounds", "0.4",
        "--gust", "0.5", "--gps-noise", "0.05", "--speedup", "20", "--out", str(out),
        "--workdir", str(tmp_path / "work"), cwd=tmp_path,
    )  # fmt: skip
    assert flown.returncode == 0, flown.stdout + flown.stderr
    env = load_envelope(out)
    assert [r.wind_mps for r in env.winds] == [0.0, 3.0]
    for row in env.winds:
        assert row.seconds_tracked > 60.0  # every drone flew planned legs
        assert 0.0 < row.p99_m <= row.p999_m <= row.max_m < 2.0
    worst = max(r.max_m for r in env.winds)
    assert f"needs a corridor of {worst:.2f} m" in flown.stdout
    # the plan is held to it: the mission's 2 m covers it; a corridor below it is refused
    ok = _ocu("plan", "-c", str(TRIO), "--envelope", str(out), "--wind-limit", "3", "--json",
              cwd=tmp_path)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["corridor_measured_m"] == round(worst, 3)
    tight = _ocu("plan", "-c", str(TRIO), "--envelope", str(out), "--wind-limit", "3",
                 "--corridor", f"{worst * 0.9:.3f}", "--separation", "9", cwd=tmp_path)  # fmt: skip
    assert tight.returncode == 2 and "narrower than the flight measured" in tight.stderr
    beyond = _ocu("plan", "-c", str(TRIO), "--envelope", str(out), "--wind-limit", "8",
                  cwd=tmp_path)  # fmt: skip
    assert beyond.returncode == 2 and "measured up to 3 m/s" in beyond.stderr
