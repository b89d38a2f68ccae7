"""End to end over real sockets and processes: sitl vehicles, one agent process each, and a real
``ocu serve`` process, driven through REST (issue 5's story, at x20 simulated time)."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.soak.service import service_for
from tests.service.ocu_process import OcuProcess, wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
SPEEDUP = 20.0


class Stack:
    def __init__(self, demo: DemoStack, ocu: OcuProcess) -> None:
        self.demo, self.ocu = demo, ocu

    def get(self, path: str) -> Any:
        return httpx.get(self.ocu.url + path, timeout=5).json()

    def post(
        self, path: str, body: dict[str, Any] | None = None, *, auth: bool = True
    ) -> httpx.Response:
        return httpx.post(
            self.ocu.url + path,
            json=body or {},
            timeout=20,
            headers=self.ocu.auth() if auth else {},
        )

    def states(self) -> dict[int, str]:
        drones = self.get("/api/drones")["drones"]
        return {
            d["drone"]: ((d["airframe"] or {}).get("agent") or {}).get("state", "none")
            for d in drones
        }

    def control(self, **cmd: Any) -> dict[str, Any]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2)
            s.sendto(json.dumps({"id": 1, **cmd}).encode(), ("127.0.0.1", self.demo.control_port))
            reply: dict[str, Any] = json.loads(s.recv(65535))
        return reply


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    work = tmp_path_factory.mktemp("e2e")
    mission = load_mission(EXAMPLE)
    demo = DemoStack(
        mission=mission, workdir=work, spares=1, speedup=SPEEDUP, battery_wh=[400.0]
    ).start()
    ocu = service_for(demo, EXAMPLE, work / "ocu.sqlite", lost_after_s=3.0)
    try:
        ocu.start()
        yield Stack(demo, ocu)
    finally:
        ocu.stop()
        demo.stop()


def test_fly_edit_restart_lose_replace_stop(stack: Stack) -> None:
    k, n = 4, 8
    wait_for("5 airframes", lambda: len(stack.get("/api/drones")["airframes"]) == 5, 20)
    assert stack.post("/api/commands/launch", auth=False).status_code == 401
    assert stack.post("/api/commands/launch", {"drones": [9]}).status_code == 422
    r = stack.post("/api/commands/launch")
    assert r.status_code == 200, r.text
    assert sorted(s["drone"] for s in r.json()["scheduled"]) == [0, 1, 2, 3]
    wait_for("all flying", lambda: set(stack.states().values()) == {"flying"} or None, 40)

    # every vertex visited by its two drones: low by j mod k, high by (j-1) mod k
    def covered() -> bool:
        cov = stack.get("/api/coverage")
        return all(
            v["low_drone"] == v["vertex"] % k and v["high_drone"] == (v["vertex"] - 1) % k
            for v in cov
        )

    wait_for("coverage by the right drones", covered, 60)
    cov = stack.get("/api/coverage")
    assert len(cov) == n and all(v["largest_gap_s"] > 0 for v in cov)

    # an edit accepted (and pushed to every drone), one rejected
    plan = stack.get("/api/plan")
    v2 = plan["cells"][0]["vertices"][2]
    ok = stack.post("/api/plan/cells/0/vertices/2", {"lat": v2["lat"] + 1e-5, "lon": v2["lon"]})
    assert ok.status_code == 200 and ok.json()["accepted"], ok.text
    centre = plan["cells"][0]["center"]
    bad = stack.post("/api/plan/cells/0/vertices/2", {"lat": centre["lat"], "lon": centre["lon"]})
    assert bad.status_code == 409 and "convex" in bad.json()["reason"]

    def pushed() -> bool:
        ev = [e for e in stack.get("/api/events?limit=500") if e["kind"] == "table_pushed"]
        return bool(ev) and "4/4" in ev[-1]["message"]

    wait_for("the edited table pushed to all 4 drones", pushed, 20)

    # the OCU dies mid-flight: the drones fly on; the restarted OCU knows everything again
    stack.ocu.kill()
    time.sleep(1.0)
    stack.ocu.start()
    wait_for(
        "state rebuilt from telemetry",
        lambda: set(stack.states().values()) == {"flying"} or None,
        5,
    )
    again = stack.get("/api/plan")
    assert again["cells"][0]["vertices"][2]["lat"] == pytest.approx(v2["lat"] + 1e-5, abs=1e-9)
    launches = [
        e
        for e in stack.get("/api/events?limit=1000")
        if e["kind"] == "launch" and e["drone"] is not None
    ]
    assert sorted(e["drone"] for e in launches) == [0, 1, 2, 3]  # nothing launched twice

    # drone 2's airframe dies: marked lost. The spare waits at the site, from where its launch
    # would pass 5 m from drone 3's a2 leg (below the 9 m requirement): refused, with the way
    # out. Carried to drone 2's pad, it replaces drone 2 and flies its cycle.
    assert stack.control(cmd="kill", sysid=3)["ok"]
    wait_for(
        "drone 2 lost",
        lambda: next(d for d in stack.get("/api/drones")["drones"] if d["drone"] == 2)["airframe"][
            "lost"
        ],
        10,
    )
    assert 5 in stack.get("/api/drones")["spares"]
    r = stack.post("/api/commands/replace", {"drone": 2, "sysid": 5})
    assert r.status_code == 409, r.text
    assert "below the required 9.00 m" in r.text and "Carry it to drone 2's pad" in r.text
    pad = stack.get("/api/plan")["pads"]["positions"][2]
    lat, lon = pad["lat"], pad["lon"]
    assert stack.control(cmd="place", sysid=5, lat=lat, lon=lon)["ok"]

    def at_pad() -> bool:
        spare = next(a for a in stack.get("/api/drones")["airframes"] if a["sysid"] == 5)
        return abs(spare["lat"] - lat) < 2e-5 and abs(spare["lon"] - lon) < 2e-5

    wait_for("the OCU hears the spare at drone 2's pad", at_pad, 10)
    r = stack.post("/api/commands/replace", {"drone": 2, "sysid": 5})
    assert r.status_code == 200, r.text
    wait_for("the spare flying as drone 2", lambda: stack.states()[2] == "flying", 40)

    def spare_id() -> int | None:  # its agent says its swarm ID in its own time
        spare = next(a for a in stack.get("/api/drones")["airframes"] if a["sysid"] == 5)
        return spare["agent"]["swarm_id"]  # type: ignore[no-any-return]

    wait_for("the spare reporting swarm ID 2", lambda: spare_id() == 2, 10)
    replaced = [e for e in stack.get("/api/events?limit=1000") if e["kind"] == "replace"]
    assert "certified access legs" in replaced[-1]["message"]

    # STOP: each drone lands at its pad on its next pass home
    r = stack.post("/api/commands/stop")
    assert r.status_code == 200, r.text
    wait_for(
        "everyone landed",
        lambda: all(s in ("landed", "none") for d, s in stack.states().items()) or None,
        60,
    )
    assert stack.states()[1] == "landed"
