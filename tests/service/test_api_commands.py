"""Operator commands over REST on a real ``ocu serve`` process: a command that no drone carried
out is never a 200."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.ocu_process import OcuProcess

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@pytest.fixture(scope="module")
def ocu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OcuProcess]:
    proc = OcuProcess(EXAMPLE, tmp_path_factory.mktemp("cmd") / "state.sqlite").start()
    yield proc
    proc.stop()


@pytest.mark.parametrize(
    ("path", "what"),
    [("land-now", "LAND NOW"), ("return-now", "RETURN NOW"), ("stop", "STOP")],
)
def test_a_command_not_carried_out_is_a_502_naming_the_drones(
    ocu: OcuProcess, path: str, what: str
) -> None:
    """No airframe answers here: the answer says which drones did not do it and why."""
    r = httpx.post(
        f"{ocu.url}/api/commands/{path}", json={"drones": [0, 2]}, headers=ocu.auth(), timeout=30
    )
    assert r.status_code == 502, r.text
    doc = r.json()
    assert doc["failed"] == [0, 2]
    assert doc["detail"].startswith(f"{what} was not carried out by drones [0, 2]")
    assert "not heard" in doc["detail"]
    assert doc["results"]["0"].startswith("failed: ")


def test_a_command_to_no_drone_in_the_air_is_a_200_with_no_results(ocu: OcuProcess) -> None:
    r = httpx.post(f"{ocu.url}/api/commands/land-now", json={}, headers=ocu.auth(), timeout=30)
    assert r.status_code == 200 and r.json() == {"results": {}}, r.text
