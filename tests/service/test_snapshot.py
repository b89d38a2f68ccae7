"""The read model: reads hand out the last built document and never build one themselves
(that is what collapsed the API under a swarm); a failed build keeps the last good one."""

from __future__ import annotations

import gzip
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
    value: list[object] = [1.0]
    snap = Snapshot(drones=lambda: {"x": value[0]}, coverage=lambda: [])
    good = snap.get("drones")
    value[0] = object()  # not JSON: never sent
    snap.refresh()
    assert snap.get("drones") == good


def test_a_nan_from_one_airframe_does_not_freeze_the_whole_document() -> None:
    """JSON has no NaN: a value an autopilot sent as NaN is shown as null, and the rest of the
    document stays fresh (the standard encoder's refusal kept a stale document for every drone
    for as long as one airframe reported NaN)."""
    fleet: list[dict[str, float]] = [{"voltage_v": 16.8, "lat": 40.0}]
    snap = Snapshot(drones=lambda: {"airframes": fleet}, coverage=lambda: [])
    fleet[0] = {"voltage_v": float("nan"), "lat": 40.1}
    snap.refresh()
    assert json.loads(snap.get("drones")) == {"airframes": [{"voltage_v": None, "lat": 40.1}]}


def test_a_large_document_is_compressed_once_and_sent_as_gzip_only_to_who_accepts_it() -> None:
    drones = [{"drone": g, "lat": 40.0 + g * 1e-5, "state": "flying"} for g in range(2000)]
    snap = Snapshot(drones=lambda: {"drones": drones}, coverage=lambda: [], period_s=3600.0)
    doc = snap.document("drones")
    assert doc.gzipped is not None and len(doc.gzipped) < len(doc.body) / 4
    assert gzip.decompress(doc.gzipped) == doc.body
    assert snap.document("drones") is doc  # made once, not per read
    assert Snapshot(drones=lambda: {"k": 4}, coverage=list).document("drones").gzipped is None
