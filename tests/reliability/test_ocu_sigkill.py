"""OCU SIGKILL mid-flight: the drones keep flying their cycles; the restarted OCU recovers every
drone's state within 5 s from its database and telemetry; nothing is launched twice.

Real processes on 127.0.0.1: the sitl swarm (x20 simulated time), one onboard agent process per
vehicle (``ocu.demo.DemoStack``) and ``ocu serve``, driven through REST. Ground truth comes from
sitl's control channel (``state``), the agents' own flight logs (``agent_N.flight.jsonl``) say
what each agent did and received. Waits for flight are generous; only the recovery is held to
the 5 s figure, counted from the restarted OCU's API answering (process start to that is Python
start-up, which a loaded machine stretches; it gets a loose bound and is printed).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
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
K, N = 4, 8
RECOVERY_S = 5.0  #: the requirement
MISSION_START = 300  #: MAV_CMD_MISSION_START, the launch command
POSITION_TOLERANCE_M = 40.0  #: OCU vs sitl truth (x20: 8 m/s is 160 m a wall second; seen < 2 m)
DOWN_S = 4.0  #: how long the OCU stays dead (80 s of mission time)
START_BOUND_S = 20.0  #: process start to recovered: loose (Python start-up on a busy machine)


def _metres(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    dn = (lat2 - lat1) * 111_320.0
    de = (lon2 - lon1) * 111_320.0 * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


@dataclass
class Truth:
    """sitl ``state`` of every vehicle, sampled in a thread from the moment all fly."""

    port: int
    sysids: list[int]
    samples: list[tuple[float, int, dict[str, Any]]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def control(self, **cmd: Any) -> dict[str, Any]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2)
            s.sendto(json.dumps({"id": 1, **cmd}).encode(), ("127.0.0.1", self.port))
            reply: dict[str, Any] = json.loads(s.recv(65535))
        assert reply["ok"], reply
        return reply

    def state(self, sysid: int) -> dict[str, Any]:
        result: dict[str, Any] = self.control(cmd="state", sysid=sysid)["result"]
        return result

    def start(self) -> None:
        def run() -> None:
            while not self._stop.wait(0.25):
                for s in self.sysids:
                    # a lost datagram on a loaded machine: the next sample counts
                    with contextlib.suppress(OSError, ValueError, AssertionError):
                        self.samples.append((time.time(), s, self.state(s)))

        self._thread = threading.Thread(target=run, name="sitl truth", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def between(self, sysid: int, t0: float, t1: float) -> list[dict[str, Any]]:
        return [st for t, s, st in list(self.samples) if s == sysid and t0 <= t <= t1]


class Stack:
    def __init__(self, demo: DemoStack, ocu: OcuProcess) -> None:
        self.demo, self.ocu = demo, ocu
        self.truth = Truth(demo.control_port, [g + 1 for g in range(K)])

    def get(self, path: str) -> Any:
        return httpx.get(self.ocu.url + path, timeout=5).json()

    def post(self, path: str, body: dict[str, Any] | None = None) -> httpx.Response:
        return httpx.post(self.ocu.url + path, json=body or {}, timeout=20, headers=self.ocu.auth())

    def drones(self) -> dict[int, dict[str, Any]]:
        return {d["drone"]: d for d in self.get("/api/drones")["drones"]}

    def events(self) -> list[dict[str, Any]]:
        """The whole event log, paged from its first event (``after=0``)."""
        out: list[dict[str, Any]] = []
        while True:
            more = self.get(f"/api/events?after={out[-1]['id'] if out else 0}&limit=5000")
            if not more:
                return out
            out += more

    def flight_log(self, sysid: int) -> list[dict[str, Any]]:
        out = []
        for line in (self.demo.workdir / f"agent_{sysid}.flight.jsonl").read_text().splitlines():
            with contextlib.suppress(ValueError):  # a line being written right now
                out.append(json.loads(line))
        return out


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    mission = load_mission(EXAMPLE)
    demo = DemoStack(
        mission=mission, workdir=tmp_path, spares=0, speedup=SPEEDUP, battery_wh=[400.0]
    ).start()
    ocu = service_for(demo, EXAMPLE, tmp_path / "ocu.sqlite", lost_after_s=3.0)
    s = Stack(demo, ocu)
    try:
        ocu.start()
        yield s
    finally:
        s.truth.stop()
        ocu.stop()
        demo.stop()


def _agent(d: dict[str, Any]) -> dict[str, Any]:
    return ((d.get("airframe") or {}).get("agent")) or {}


def _holders_right(cov: list[dict[str, Any]]) -> list[str]:
    """Vertices whose last low/high visit is not by its cycle's drone (j mod k, (j-1) mod k)."""
    wrong = []
    for v in cov:
        j = v["vertex"]
        if v["low_drone"] is not None and v["low_drone"] != j % K:
            wrong.append(f"vertex {j} low by drone {v['low_drone']}")
        if v["high_drone"] is not None and v["high_drone"] != (j - 1) % K:
            wrong.append(f"vertex {j} high by drone {v['high_drone']}")
    return wrong


def test_ocu_sigkill_mid_flight(stack: Stack) -> None:
    wait_for("4 airframes", lambda: len(stack.get("/api/drones")["airframes"]) == K, 30)
    r = stack.post("/api/commands/launch")
    assert r.status_code == 200, r.text
    assert sorted(s["drone"] for s in r.json()["scheduled"]) == list(range(K))

    # -- all four fly their cycles, and every vertex has been visited by its two drones -------
    wait_for(
        "all flying",
        lambda: {_agent(d).get("state") for d in stack.drones().values()} == {"flying"},
        60,
    )
    stack.truth.start()

    def covered() -> bool:
        cov = stack.get("/api/coverage")
        return all(v["low_drone"] is not None and v["high_drone"] is not None for v in cov)

    wait_for("every vertex visited low and high", covered, 60)

    # -- what the OCU knows before it dies ---------------------------------------------------
    before = stack.drones()
    cov_before = {(v["cell"], v["vertex"]): v for v in stack.get("/api/coverage")}
    events_before = stack.events()
    plan_before = stack.get("/api/plan")
    assert not _holders_right(list(cov_before.values())), _holders_right(list(cov_before.values()))
    for g, d in before.items():
        a = _agent(d)
        assert d["sysid"] == g + 1 and a["swarm_id"] == d["swarm_id"], d
        assert a["state"] == "flying" and a["leg_to"] is not None, d
        assert d["airframe"]["battery_pct"] is not None, d

    # -- SIGKILL; the drones fly on --------------------------------------------------------
    stack.ocu.kill()
    killed = time.time()
    legs_at_kill = {g: _legs(stack, g + 1, 0.0) for g in range(K)}

    def legs_advanced() -> bool:
        return all(_legs(stack, g + 1, killed) >= 2 for g in range(K))

    time.sleep(DOWN_S)
    wait_for("every drone's legs advancing while the OCU is down", legs_advanced, 30)
    back = time.time()
    for g in range(K):
        seen = stack.truth.between(g + 1, killed, back)
        assert len(seen) >= 5, f"drone {g}: too few ground-truth samples ({len(seen)})"
        assert all(s["alive"] and s["armed"] and s["airborne"] for s in seen), (g, seen)
        assert min(s["relative_alt"] for s in seen) > 10.0, (g, seen)
        moved = sum(  # path length, sample to sample (a cycle may come back near its start)
            _metres(a["lat"], a["lon"], b["lat"], b["lon"])
            + abs(b["relative_alt"] - a["relative_alt"])
            for a, b in itertools.pairwise(seen)
        )
        assert moved > 50.0, f"drone {g} moved only {moved:.1f} m while the OCU was down"
        assert _legs(stack, g + 1, 0.0) > legs_at_kill[g]

    # -- restart: every drone's state recovered within 5 s ---------------------------------
    # Held to 5 s from the API answering: process start to the API is Python start-up (imports),
    # ~1.3 s here alone but 3-5 s on a 2-core machine shared with the x20 swarm and another
    # user; it gets a loose bound so a start-up regression still shows.
    t_start = time.monotonic()
    restart_wall = time.time()
    stack.ocu.start(timeout=30)
    t_api = time.monotonic()
    problems: list[str] = []
    offsets: dict[int, float] = {}

    def recovered() -> bool:
        problems.clear()
        now = stack.drones()
        truth = {g: stack.truth.state(g + 1) for g in range(K)}
        for g in range(K):
            d, old, a = now[g], before[g], _agent(now[g])
            af = d["airframe"]
            if af is None:
                problems.append(f"drone {g}: no airframe")
                continue
            if d["sysid"] != old["sysid"] or af["sysid"] != old["sysid"]:
                problems.append(f"drone {g}: airframe {af['sysid']}, was {old['sysid']}")
            if a.get("swarm_id") != old["swarm_id"] or d["swarm_id"] != old["swarm_id"]:
                problems.append(f"drone {g}: swarm id {a.get('swarm_id')}, was {old['swarm_id']}")
            if a.get("state") != "flying" or af["lost"]:
                problems.append(f"drone {g}: state {a.get('state')}, lost {af['lost']}")
            if a.get("leg_to") is None or a.get("leg_from") is None:
                problems.append(f"drone {g}: leg unknown")
            if af["battery_pct"] is None:
                problems.append(f"drone {g}: battery unknown")
            if af["last_seen"] < restart_wall or af["lat"] is None:
                problems.append(f"drone {g}: no telemetry since the restart")
                continue
            off = offsets[g] = _metres(af["lat"], af["lon"], truth[g]["lat"], truth[g]["lon"])
            if off > POSITION_TOLERANCE_M:
                problems.append(f"drone {g}: position {off:.0f} m from the truth")
        cov = stack.get("/api/coverage")
        problems.extend(_holders_right(cov))
        for v in cov:
            old_v = cov_before[(v["cell"], v["vertex"])]
            for lvl in ("low_at", "high_at"):
                if v[lvl] is None or v[lvl] < old_v[lvl]:
                    problems.append(f"vertex {v['vertex']}: {lvl} {v[lvl]} < {old_v[lvl]}")
        return not problems

    while not recovered():
        assert time.monotonic() - t_api < 20.0, f"not recovered after 20 s: {problems}"
        time.sleep(0.05)
    done = time.monotonic()
    took, boot = done - t_api, t_api - t_start
    print(
        f"\nOCU recovered all {K} drones {took:.2f} s after its API answered "
        f"({boot + took:.2f} s after its process started); positions within "
        f"{max(offsets.values()):.1f} m of the truth"
    )
    assert took <= RECOVERY_S, f"recovery took {took:.2f} s after the API answered"
    assert boot + took <= START_BOUND_S, f"the OCU took {boot:.2f} s to answer at all"

    # -- nothing lost from the database ----------------------------------------------------
    time.sleep(3.0)  # long enough for a wrongly resumed launch (or a 'lost' verdict) to show
    events_after = stack.events()
    missing = {e["id"] for e in events_before} - {e["id"] for e in events_after}
    assert not missing, f"events lost across the restart: {sorted(missing)}"
    by_id = {e["id"]: e for e in events_after}
    assert all(by_id[e["id"]] == e for e in events_before), "an event changed across the restart"
    assert len(events_after) > len(events_before)
    assert stack.get("/api/plan") == plan_before, "the plan changed across the restart"
    said = [e for e in events_after if e["kind"] == "recovered"]
    assert len(said) == 1, f"expected one 'recovered' event (after the restart only): {said}"
    assert said[0]["data"]["seconds"] <= RECOVERY_S, said
    assert said[0]["data"]["states"] == {str(g): "flying" for g in range(K)}, said

    # -- nothing launched twice ------------------------------------------------------------
    launches = [e for e in events_after if e["kind"] == "launch"]
    assert len([e for e in launches if e["drone"] is None]) == 1, launches
    assert sorted(e["drone"] for e in launches if e["drone"] is not None) == list(range(K))
    lost = [e for e in events_after if e["kind"] in ("lost", "launch_failed", "relaunch")]
    assert not lost, lost
    end = time.time()
    for g in range(K):
        log = stack.flight_log(g + 1)
        starts = [e for e in log if e["event"] == "command" and e["command"] == MISSION_START]
        assert len(starts) == 1, f"agent {g + 1} received the launch {len(starts)} times"
        took_off = [e for e in log if e["event"] == "state" and e["state"] == "taking_off"]
        assert len(took_off) == 1, f"agent {g + 1} took off {len(took_off)} times"
        seen = stack.truth.between(g + 1, 0.0, end)
        assert all(s["alive"] and s["armed"] and s["airborne"] for s in seen), (
            f"drone {g} left the air (or disarmed) at some point"
        )
        assert _agent(stack.drones()[g])["state"] == "flying"


def _legs(stack: Stack, sysid: int, since: float) -> int:
    return sum(1 for e in stack.flight_log(sysid) if e["event"] == "leg" and e["t"] > since)
