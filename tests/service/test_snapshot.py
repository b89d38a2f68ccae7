"""The read model: reads hand out the last built document and never build one themselves
(that is what collapsed the API under a swarm); a failed build keeps the last good one."""

from __future__ import annotations

import json
from typing import Any

from ocu.service.snapshot import Snapshot


def test_reads_never_build_and_a_refresh_shows_the_new_state() -> None:
    calls = {"drones": 0}
    state: dict[str, Any] = {"k": 4}

    def drones() -> dict[str, Any]:
        calls["drones"] += 1
        return dict(state)

    snap = Snapshot(drones=drones, coverage=lambda: [], period_s=3600.0)  # the thread not run
    first = snap.get("drones")
    for _ in range(1000):
        assert snap.get("drones") is first
    assert calls["drones"] == 1 and json.loads(first) == {"k": 4}
    state["k"] = 3
    snap.refresh()
    assert json.loads(snap.get("drones")) == {"k": 3} and calls["drones"] == 2


def test_a_document_that_cannot_be_built_keeps_the_last_good_one() -> None:
    value: list[float] = [1.0]
    snap = Snapshot(drones=lambda: {"x": value[0]}, coverage=lambda: [])
    good = snap.get("drones")
    value[0] = float("nan")  # not JSON: never sent
    snap.refresh()
    assert snap.get("drones") == good
