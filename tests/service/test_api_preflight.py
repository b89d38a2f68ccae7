"""The preflight over REST, on a real ``ocu serve`` process: the profile with each rule's
reason, the landing-in-place measurement of the plan (and its warning before any launch), and
a re-check that needs the token and an airframe that was heard."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.ocu_process import OcuProcess, wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@pytest.fixture(scope="module")
def ocu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OcuProcess]:
    proc = OcuProcess(EXAMPLE, tmp_path_factory.mktemp("pf") / "state.sqlite").start()
    yield proc
    proc.stop()


def test_the_profile_and_the_landing_in_place_figures_are_served(ocu: OcuProcess) -> None:
    doc = wait_for("the descent measured", lambda: (
        d := httpx.get(f"{ocu.url}/api/preflight").json())["descent"] and d, 30.0)  # fmt: skip
    assert doc["mode"] == "correct" and doc["airframes"] == {}
    rules = {r["name"]: r for r in doc["rules"]}
    assert rules["FS_THR_ENABLE"]["wants"] == "0" and "RTL" in rules["FS_THR_ENABLE"]["why"]
    assert rules["BATT_CAPACITY"]["fix"] is None  # only the operator knows the battery
    descent = doc["descent"]
    assert descent["action"] == "land in place" and descent["safe"] is False
    assert 0.0 < descent["clear_share"] < 1.0 and descent["min_m"] == 0.0
    said = wait_for("the warning before any launch", lambda: [
        e for e in httpx.get(f"{ocu.url}/api/events").json() if e["kind"] == "landing_in_place"
    ], 10.0)  # fmt: skip
    assert len(said) == 1 and said[0]["level"] == "warning"
    assert f"{100 * descent['clear_share']:.0f} % of the route" in said[0]["message"]


def test_a_recheck_needs_the_token_and_a_heard_airframe(ocu: OcuProcess) -> None:
    assert httpx.post(f"{ocu.url}/api/preflight/7").status_code == 401
    r = httpx.post(f"{ocu.url}/api/preflight/7", headers=ocu.auth())
    assert r.status_code == 404 and "has not been heard" in r.json()["detail"]
