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


def test_every_drones_fence_is_served_with_its_measured_clearances(ocu: OcuProcess) -> None:
    doc = httpx.get(f"{ocu.url}/api/fence").json()
    requirement = doc["margin_m"]
    assert requirement == 9.0 and len(doc["drones"]) == 4 and doc["airframes"] == {}
    for f in doc["drones"]:
        # the legs and pad inside by the margin, a landing on the edge clear of the cell
        assert f["inner_m"] >= requirement - 1e-3 and f["breach_safe"] is True
        assert 3 <= len(f["vertices"]) <= 70 and f["ceiling_m"] == 120.0
    one = httpx.get(f"{ocu.url}/api/fence", params={"drone": 2}).json()
    assert [f["drone"] for f in one["drones"]] == [2] and one["drones"][0] == doc["drones"][2]
    r = httpx.get(f"{ocu.url}/api/fence", params={"drone": 4})
    assert r.status_code == 404 and "drone 4 is not in this plan" in r.json()["detail"]
    assert httpx.get(f"{ocu.url}/api/preflight").json()["fence"]["margin_m"] == requirement
