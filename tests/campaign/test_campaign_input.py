"""A bad campaign file is refused before anything flies, saying which key and what is wrong."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from ocu.campaign.spec import load_campaign
from ocu.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "configs" / "example.toml"
OCU = str(Path(sys.executable).parent / "ocu")
HEAD = f'[campaign]\nmission = "{MISSION}"\nruns = 3\n'

#: what pydantic says when its own wording leaks through (union branches, validator names...)
NOISE = re.compile(
    r"function-after|function-before|\.float\b|\.int\b|\.str\b|\.tuple|Value error|"
    r"Extra inputs|Field required|tagged-union|model_type",
)


def _soak(body: str) -> str:
    return HEAD + "[soak]\n" + body


# (file text, the key the message names, what it says is wrong)
BAD = [
    pytest.param("[soak]\nwind = 2.0\n", "[campaign]", "missing", id="no [campaign]"),
    pytest.param(f'[campaign]\nmission = "{MISSION}"\n', "campaign.runs", "missing", id="no runs"),
    pytest.param(
        f'[campaign]\nmission = "{MISSION}"\nruns = 0\n',
        "campaign.runs",
        ">= 1|at least 1|greater than or equal to 1",
        id="runs = 0",
    ),
    pytest.param(
        _soak("wnd = 3.0\n"), "soak.wnd", "unknown key.*did you mean 'wind'", id="a typo in [soak]"
    ),
    pytest.param(
        HEAD + "retry = 2\n",
        "campaign.retry",
        "unknown key.*did you mean 'retries'",
        id="a typo in [campaign]",
    ),
    pytest.param(
        _soak("wind = [6.0, 2.0]\n"), "soak.wind", r"MIN <= MAX.*\[6\.0, 2\.0\]", id="MIN > MAX"
    ),
    pytest.param(_soak("wind = -1.5\n"), "soak.wind", "at least 0, got -1.5", id="negative wind"),
    pytest.param(
        _soak("wind = [-1.0, 3.0]\n"),
        "soak.wind",
        "at least 0, got -1",
        id="negative wind in a range",
    ),
    pytest.param(
        _soak("loss = 150.0\n"), "soak.loss", r"within 0\.\.100, got 150", id="loss > 100"
    ),
    pytest.param(_soak("kills = 1.5\n"), "soak.kills", "whole number, got 1.5", id="a count 1.5"),
    pytest.param(
        _soak("link_cuts = [0, 1.5]\n"),
        "soak.link_cuts",
        "whole number, got 1.5",
        id="a count 1.5 in a range",
    ),
    pytest.param(
        _soak("gps_noise = [0.4, 0.1]\n"),
        "soak.gps_noise",
        r"MIN <= MAX.*\[0\.4, 0\.1\]",
        id="gps_noise MIN > MAX",
    ),
    pytest.param(
        _soak("gps_noise = 0.3\n"),
        "soak.gps_noise",
        r"\[MIN, MAX\] pair.*0\.3",
        id="gps_noise a number",
    ),
    pytest.param(
        _soak("battery_wh = [0.0, 50.0]\n"), "soak.battery_wh", "0 < MIN", id="battery_wh MIN 0"
    ),
    pytest.param(
        _soak('launch = "sideways"\n'),
        "soak.launch",
        "'schedule' or 'random'.*'sideways'",
        id="launch sideways",
    ),
    pytest.param(
        _soak('launch = ["random", "sideways"]\n'),
        "soak.launch",
        "'sideways'",
        id="launch sideways in a list",
    ),
    pytest.param(
        _soak("launch = 3\n"), "soak.launch", "'schedule' or 'random'.*got 3", id="launch a number"
    ),
    pytest.param(_soak("launch = []\n"), "soak.launch", "at least one", id="launch empty"),
    pytest.param(
        _soak('wind = "fast"\n'),
        "soak.wind",
        "number or a \\[MIN, MAX\\].*'fast'",
        id="wind a word",
    ),
    pytest.param(
        _soak("wind = [1.0, 2.0, 3.0]\n"),
        "soak.wind",
        "number or a \\[MIN, MAX\\]",
        id="wind three numbers",
    ),
    pytest.param(
        _soak("wind = true\n"), "soak.wind", "number or a \\[MIN, MAX\\].*True", id="wind true"
    ),
    pytest.param(_soak("wind = inf\n"), "soak.wind", "finite", id="wind inf"),
    pytest.param(_soak("minutes = 0\n"), "soak.minutes", "at least 0.001, got 0", id="minutes 0"),
    pytest.param(
        _soak("kills = [0, 2]\nspares = [1, 3]\n"),
        "spares",
        "at least kills",
        id="fewer spares than kills",
    ),
    pytest.param(
        _soak("spares = 0\n"), "spares", "at least kills", id="spares 0 and the soak's one kill"
    ),
    pytest.param("soak = 3\n" + HEAD, "soak: is a table", "got 3", id="[soak] not a table"),
    pytest.param(
        '[campaign]\nmission = "no-such-mission.toml"\nruns = 3\n',
        "campaign.mission",
        "does not exist",
        id="no such mission",
    ),
    pytest.param("this is not = = TOML\n", "is not valid TOML", "line 1", id="not TOML"),
]


@pytest.mark.parametrize(("text", "key", "wrong"), BAD)
def test_a_bad_campaign_file_says_which_key_and_what_is_wrong(
    tmp_path: Path, text: str, key: str, wrong: str
) -> None:
    path = tmp_path / "campaign.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_campaign(path)
    msg = str(err.value)
    assert str(path) in msg
    assert key in msg, msg
    assert re.search(wrong, msg), msg
    assert not NOISE.search(msg), msg


def test_the_missing_mission_is_named_where_it_was_looked_for(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "campaign.toml"
    path.write_text('[campaign]\nmission = "../m.toml"\nruns = 1\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape(str((tmp_path / "m.toml").resolve()))):
        load_campaign(path)


def test_a_campaign_file_that_does_not_exist(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_campaign(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    "soak",
    [
        "kills = [0, 2]\nspares = [2, 5]\n",  # every draw has a spare per kill
        "kills = 0\nspares = 0\n",
        "spares = 1\n",  # the soak's one kill
        "kills = [0, 3]\n",  # spares left to the soak's advisor
        "wind = 0\nloss = 100\nminutes = 0.001\nkills = 1000\nspares = 1000\n",  # the bounds
        "gps_noise = [0, 0]\nbattery_wh = [0.001, 0.001]\n",
        'launch = ["random"]\n',
    ],
)
def test_good_files_at_the_edges_load(tmp_path: Path, soak: str) -> None:
    path = tmp_path / "campaign.toml"
    path.write_text(HEAD + "[soak]\n" + soak, encoding="utf-8")
    load_campaign(path).draw(0)


def _ocu(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [OCU, *args], capture_output=True, text=True, timeout=120, cwd=ROOT, check=False
    )


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        (HEAD + "[soak]\nwnd = 3.0\n", "soak.wnd: unknown key (did you mean 'wind'?"),
        (HEAD + "[soak]\nwind = [6.0, 2.0]\n", "soak.wind: [MIN, MAX] needs MIN <= MAX"),
    ],
    ids=["typo", "min-above-max"],
)
def test_the_cli_refuses_a_bad_file_with_exit_2(tmp_path: Path, text: str, reason: str) -> None:
    path = tmp_path / "campaign.toml"
    path.write_text(text, encoding="utf-8")
    done = _ocu("campaign", str(path), "--dry-run")
    assert done.returncode == 2, done.stdout + done.stderr
    assert "error:" in done.stderr and reason in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert "ocu soak" not in done.stdout  # nothing was drawn, let alone flown


def test_the_cli_dry_run_prints_each_runs_command(tmp_path: Path) -> None:
    done = _ocu("campaign", "configs/campaign.toml", "--dry-run", "--runs", "3")
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 3, done.stdout
    for i, line in enumerate(lines):
        assert line.startswith(f"run {i}: ocu soak --config {MISSION} --seed "), line
    # the three printed are the file's first three draws, not a fresh sample
    c = load_campaign(ROOT / "configs" / "campaign.toml")
    assert lines == [f"run {i}: {c.draw(i).replay()}" for i in range(3)]
