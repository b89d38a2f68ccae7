"""The corridor envelope (ocu.safety.envelope): a mission's corridor_m is held to the cross-track
measured in flight up to its wind limit, by ``ocu plan --envelope`` (exit 2) and by ``ocu
serve`` (refuses to start; POST /api/plan answers 409), with the figure and the way out."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import httpx
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ocu.errors import ConfigError, CorridorError
from ocu.safety.envelope import Envelope, check_corridor, load_envelope
from ocu.soak.envelope import wind_steps
from tests.ocu.test_cli_plan import EXAMPLE, run_ocu
from tests.service.ocu_process import OcuProcess


def _row(wind: float, worst: float) -> dict[str, Any]:
    return {
        "wind_mps": wind, "p99_m": worst * 0.6, "p999_m": worst * 0.8, "max_m": worst,
        "fraction_outside": 0.0, "seconds_tracked": 600.0,
    }  # fmt: skip


def _envelope(rows: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "kind": "circulant-swarm corridor envelope", "version": 1,
        "autopilot": "sitl stand-in", "mission": "configs/example.toml",
        "gust_mps": 1.0, "gps_noise_m": 0.1, "corridor_flown_m": 2.0, "winds": rows,
    }  # fmt: skip


def _write(tmp: Path, rows: list[dict[str, Any]]) -> Path:
    path = tmp / "envelope.json"
    path.write_text(json.dumps(_envelope(rows)), encoding="utf-8")
    return path


ROWS = [_row(0.0, 0.4), _row(4.0, 1.1), _row(8.0, 1.7), _row(12.0, 3.2)]


def test_the_corridor_needed_is_the_worst_excursion_up_to_the_wind_limit() -> None:
    env = Envelope.model_validate(_envelope(ROWS))
    assert env.required_corridor(8.0)[0] == 1.7  # the 12 m/s row is beyond the limit
    assert env.required_corridor(5.0)[0] == 1.1
    assert env.required_corridor(12.0)[0] == 3.2
    assert check_corridor(2.0, 8.0, env) == 1.7
    with pytest.raises(CorridorError) as err:
        check_corridor(1.5, 8.0, env)
    text = str(err.value)
    assert "1.70 m off the planned leg at 8 m/s" in text and "corridor_m >= 1.7" in text


def test_an_envelope_that_stops_short_of_the_wind_limit_is_refused() -> None:
    env = Envelope.model_validate(_envelope(ROWS[:2]))
    with pytest.raises(CorridorError, match=r"measured up to 4 m/s .* up to 8 m/s"):
        check_corridor(5.0, 8.0, env)


@given(st.lists(st.tuples(st.floats(0, 20), st.floats(0, 10)), min_size=1, max_size=8))
def test_a_corridor_at_the_figure_passes_and_just_below_it_fails(
    rows: list[tuple[float, float]],
) -> None:
    env = Envelope.model_validate(_envelope([_row(w, m) for w, m in rows]))
    limit = env.max_wind_mps
    needed = max(m for _, m in rows)
    assert check_corridor(needed, limit, env) == needed
    if needed > 0.01:
        with pytest.raises(CorridorError):
            check_corridor(needed - 0.01, limit, env)


def test_a_file_that_is_not_an_envelope_says_so(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_envelope(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(ConfigError, match="not readable JSON"):
        load_envelope(bad)
    bad.write_text(json.dumps({**_envelope(ROWS), "winds": []}), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"not a corridor envelope \(winds"):
        load_envelope(bad)
    nan = _envelope([{**_row(0.0, 1.0), "max_m": float("nan")}])
    bad.write_text(json.dumps(nan), encoding="utf-8")
    with pytest.raises(ConfigError, match="max_m"):
        load_envelope(bad)


def test_wind_steps_cover_the_limit() -> None:
    assert wind_steps(8.0, 2.0) == (0.0, 2.0, 4.0, 6.0, 8.0)
    assert wind_steps(5.0, 2.0) == (0.0, 2.0, 4.0, 5.0)
    assert wind_steps(0.0, 1.0) == (0.0,)


def test_ocu_plan_holds_the_corridor_to_the_envelope(tmp_path: Path) -> None:
    env = _write(tmp_path, ROWS)
    ok = run_ocu(["plan", "-c", str(EXAMPLE), "--envelope", str(env), "--json"], tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["corridor_measured_m"] == 1.7
    narrow = run_ocu(
        ["plan", "-c", str(EXAMPLE), "--envelope", str(env), "--wind-limit", "12"], tmp_path
    )
    assert narrow.returncode == 2
    assert "error: corridor_m = 2 m is narrower than the flight measured" in narrow.stderr
    assert "3.20 m off the planned leg at 12 m/s" in narrow.stderr
    short = run_ocu(
        ["plan", "-c", str(EXAMPLE), "--envelope", str(env), "--wind-limit", "15"], tmp_path
    )
    assert short.returncode == 2 and "measured up to 12 m/s" in short.stderr


def test_ocu_serve_refuses_a_corridor_below_the_envelope(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tight = _write(tmp_path, [_row(0.0, 1.0), _row(8.0, 2.5)])
    monkeypatch.setenv("OCU_ENVELOPE", str(tight))
    serve = subprocess.run(
        [*OcuProcess(EXAMPLE, tmp_path / "a.sqlite").command()],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )  # fmt: skip
    assert serve.returncode == 2
    assert "corridor_m = 2 m is narrower than the flight measured" in serve.stderr
    assert "2.50 m" in serve.stderr


def test_a_new_plan_with_a_corridor_below_the_envelope_is_409(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("OCU_ENVELOPE", str(_write(tmp_path, ROWS)))
    proc = OcuProcess(EXAMPLE, tmp_path / "state.sqlite").start()
    try:
        cfg = {
            "k": 3, "n": 6, "site": {"lat": 40.0, "lon": -74.0},
            "area": {"center": {"lat": 40.004, "lon": -74.0}, "radius_m": 250.0},
            "low_m": 30.0, "high_m": 110.0, "separation_m": 3.0, "corridor_m": 1.0,
        }  # fmt: skip
        before = httpx.get(proc.url + "/api/plan").json()
        r = httpx.post(proc.url + "/api/plan", json=cfg, headers=proc.auth())
        assert r.status_code == 409, r.text
        assert "corridor_m = 1 m is narrower" in r.json()["detail"]
        assert httpx.get(proc.url + "/api/plan").json()["plan_id"] == before["plan_id"]
        r = httpx.post(proc.url + "/api/plan", json={**cfg, "corridor_m": 1.8}, headers=proc.auth())
        assert r.status_code == 200, r.text
    finally:
        proc.stop()
