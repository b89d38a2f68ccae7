"""Three cells flown end to end (issue 15): sitl vehicles on their cells' pads, one agent
process each, a real ``ocu serve``, driven through REST. Each drone holds only its own cell's
table, every vertex of every cell is visited by its own two drones, no separation is lost; a
cell launches and STOPs by itself (on its own slots of the plan's schedule) while the others fly
on, and STOP brings all nine home."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.soak.service import service_for
from tests.service.ocu_process import OcuProcess, wait_for

SPEEDUP = 20.0
MISSION = """
[mission]
k = 3
n = 6
low_m = 30.0
high_m = 100.0
ceiling_m = 120.0
separation_m = 5.0
corridor_m = 2.0

[mission.site]
lat = 40.0
lon = -74.0

[mission.area]
center = { lat = 40.0030, lon = -74.0 }
radius_m = 200.0

[mission.pads]
layout = "radial"
offset_m = 10.0

[mission.cells]
drones = 9
radius_m = 45.0
"""


def _get(ocu: OcuProcess, path: str) -> Any:
    return httpx.get(ocu.url + path, timeout=10).json()


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OcuProcess]:
    work = tmp_path_factory.mktemp("cells")
    path = work / "cells.toml"
    path.write_text(MISSION)
    demo = DemoStack(
        mission=load_mission(path), workdir=work, spares=0, speedup=SPEEDUP, battery_wh=[400.0]
    ).start()
    ocu = service_for(demo, path, work / "ocu.sqlite", lost_after_s=3.0)
    try:
        ocu.start()
        yield ocu
    finally:
        ocu.stop()
        demo.stop()


def test_three_cells_fly_their_own_tables_and_come_home(flown: OcuProcess) -> None:
    ocu = flown
    plan = _get(ocu, "/api/plan")
    assert [c["k"] for c in plan["cells"]] == [3, 3, 3]
    tables = [_get(ocu, f"/api/plan/waypoints?cell={c}") for c in range(3)]
    assert all(len(t) == 2 * 6 + 3 + 1 for t in tables)  # each cell's own: 16 items
    assert len({(t[1]["lat"], t[1]["lon"]) for t in tables}) == 3  # three different tables
    wait_for("9 airframes", lambda: len(_get(ocu, "/api/drones")["airframes"]) == 9, 30)

    def post(path: str, body: dict[str, Any]) -> httpx.Response:
        return httpx.post(ocu.url + path, json=body, headers=ocu.auth(), timeout=30)

    def state_of() -> dict[int, str]:
        return {
            d["drone"]: ((d["airframe"] or {}).get("agent") or {}).get("state", "none")
            for d in _get(ocu, "/api/drones")["drones"]
        }

    def states() -> set[str]:
        return set(state_of().values())

    # cell 1 alone, on its own slots of the plan's schedule (not all at once)
    assert post("/api/commands/launch", {"cells": [1], "drones": [0]}).status_code == 422
    assert "cells [7] are not in the plan" in post("/api/commands/launch", {"cells": [7]}).text
    r = post("/api/commands/launch", {"cells": [1]})
    assert r.status_code == 200, r.text
    due = {s["drone"]: s["at"] for s in r.json()["scheduled"]}
    assert sorted(due) == [3, 4, 5]
    slots = {x["drone"]: x["launch_s"] for x in plan["schedule"] if x["drone"] in due}
    first = min(slots.values())
    for d, at in due.items():  # the schedule's offsets, at the stand-in's x20
        assert at - min(due.values()) == pytest.approx((slots[d] - first) / SPEEDUP, abs=0.05)
    wait_for("cell 1 flying", lambda: {state_of()[d] for d in (3, 4, 5)} == {"flying"}, 90)
    assert {state_of()[d] for d in (0, 1, 2, 6, 7, 8)} <= {"idle", "none"}  # the others wait
    r = post("/api/commands/launch", {})
    assert r.status_code == 200, r.text
    assert sorted(s["drone"] for s in r.json()["scheduled"]) == [0, 1, 2, 6, 7, 8]

    wait_for("all nine flying", lambda: states() == {"flying"} or None, 90)

    def covered() -> bool:
        """Vertex j of cell c: low by the cell's drone j mod k, high by (j - 1) mod k."""
        cov = _get(ocu, "/api/coverage")
        return len(cov) == 18 and all(
            v["low_drone"] == 3 * v["cell"] + v["vertex"] % 3
            and v["high_drone"] == 3 * v["cell"] + (v["vertex"] - 1) % 3
            for v in cov
        )

    wait_for("every vertex of every cell visited by its own drones", covered, 120)
    safety = _get(ocu, "/api/drones")["safety"]
    assert safety["alarms"] == [], safety
    low = safety["all_time_min"]
    assert low is None or low["distance_m"] >= 5.0, low
    # each drone's leg judged against its own cell's table: within the corridor (another
    # cell's seqs would put it tens of metres off)
    xte = [x for x in safety["cross_track"] if x["cross_track_m"] is not None]
    assert len(xte) == 9 and max(x["cross_track_m"] for x in xte) <= 2.0, xte
    # STOP cell 2: its drones land at their pads, the other cells fly on
    r = post("/api/commands/stop", {"cells": [2]})
    assert r.status_code == 200, r.text
    assert sorted(int(d) for d in r.json()["results"]) == [6, 7, 8]
    home = {"landed", "idle", "stopped"}
    wait_for("cell 2 landed", lambda: {state_of()[d] for d in (6, 7, 8)} <= home or None, 120)
    assert {state_of()[d] for d in range(6)} == {"flying"}
    r = post("/api/commands/stop", {})
    assert r.status_code == 200, r.text
    wait_for("all nine landed", lambda: states() <= home or None, 120)
    alarms = [e for e in _get(ocu, "/api/events?limit=2000") if e["level"] == "alarm"]
    assert alarms == [], alarms
