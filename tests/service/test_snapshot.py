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


def _drones_doc(n: int, lat: float) -> dict[str, Any]:
    from ocu.fleet.airframe import Airframe

    airframes = []
    for i in range(n):
        a = Airframe(sysid=i + 1, first_seen=0.0, lat=lat + i * 1e-5, lon=-74.000123456789)
        a.alt_rel_m, a.heading_deg, a.battery_pct, a.mode = 31.2345, 181.7, 88, "GUIDED"
        a.preflight = {"state": "passed", "note": "", "checked_at": 1.0, "differences": []}
        airframes.append(a.json())
    drones = [
        {"drone": i, "cell": 0, "swarm_id": i, "sysid": i + 1, "airframe": airframes[i]}
        for i in range(n)
    ]
    link = {"signed": False, "warning": "unsigned"}
    return {"at": 1.0, "drones": drones, "airframes": airframes, "spares": [], "link": link}


def test_the_page_view_holds_what_the_map_shows_made_once_per_build() -> None:
    lat = [40.001536699999996]
    snap = Snapshot(drones=lambda: _drones_doc(50, lat[0]), coverage=lambda: [], period_s=3600.0)
    first = snap.view("page")
    assert all(snap.view("page") is first for _ in range(100))  # one build: one view
    page, full = json.loads(first), json.loads(snap.get("drones"))
    assert len(first) * 3 < len(snap.get("drones"))  # a fraction of the bytes
    assert "airframes" not in page and page["link"] == {"warning": "unsigned"}
    for shown, whole in zip(page["drones"], full["drones"], strict=True):
        a, w = shown["airframe"], whole["airframe"]
        assert shown["swarm_id"] == whole["swarm_id"] and a["sysid"] == w["sysid"]
        assert abs(a["lat"] - w["lat"]) < 1e-7 and abs(a["lon"] - w["lon"]) < 1e-7
        assert (a["mode"], a["battery_pct"], a["alt_rel_m"]) == ("GUIDED", 88, 31.2)
        assert a["agent"] == {k: w["agent"][k] for k in ("state", "leg_from", "leg_to")}
        assert a["preflight"] == {"state": "passed", "note": ""}
    lat[0] = 41.0
    snap.refresh()
    again = json.loads(snap.view("page"))
    assert again["drones"][0]["airframe"]["lat"] == 41.0
