"""Bad input to ``ocu soak`` and to the stack's service config gets a clear error, and starts
nothing."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.errors import ConfigError
from ocu.soak.service import OCU

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--minutes", "nan"], "finite number"),
        (["--speedup", "inf"], "finite number"),
        (["--minutes", "0"], "must be positive"),
        (["--loss", "130"], "within 0..100"),
        (["--kills", "2", "--spares", "1"], "fewer than --kills"),
        (["--battery-wh", "90", "40"], "MIN <= MAX"),
        (["--gps-noise", "-1", "1"], "cannot be negative"),
        (["--battery-wh", "20", "30"], "cannot fly one round"),  # and says the least that can
        (["--launch", "sometimes"], "'schedule' or 'random'"),
    ],
)
def test_bad_soak_options_exit_2_with_the_reason(
    tmp_path: Path, args: list[str], said: str
) -> None:
    out = subprocess.run(
        [OCU, "soak", "--workdir", str(tmp_path / "w"), *args],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert said in out.stderr
    assert not (tmp_path / "w").exists()  # nothing was started


def test_a_mission_with_its_own_service_table_is_refused(tmp_path: Path) -> None:
    stack = DemoStack(mission=load_mission(EXAMPLE), workdir=tmp_path)
    mission = tmp_path / "m.toml"
    mission.write_text(EXAMPLE.read_text() + '\n[service]\nmavlink = ["udpin:127.0.0.1:1"]\n')
    with pytest.raises(ConfigError, match="has a \\[service\\] table of its own"):
        stack.write_service_config(mission, tmp_path / "out.toml")
    written = stack.write_service_config(EXAMPLE, tmp_path / "out.toml", lost_after_s=3.0)
    text = written.read_text()
    assert text.startswith(EXAMPLE.read_text()) and "\nlost_after_s = 3.0\n" in text


def test_a_stack_that_fails_to_start_ends_what_it_started(tmp_path: Path) -> None:
    stack = DemoStack(
        mission=load_mission(EXAMPLE), workdir=tmp_path,
        sitl_args=["--record", str(tmp_path / "t.f8"), "--record-every", "0"],  # refused
    )  # fmt: skip
    with pytest.raises(RuntimeError, match="sitl did not start"):
        stack.start()
    assert stack.procs == {}  # stopped and forgotten: nothing left running
    assert "record interval must be > 0" in (tmp_path / "sitl.log").read_text()
