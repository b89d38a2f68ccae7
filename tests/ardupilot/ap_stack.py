"""The product against real ArduCopter SITL: ``ocu serve`` on each instance's SERIAL0 and one
``python -m firmware_rules`` agent on its SERIAL1, as on a drone (companion computer on a
telemetry port), driven through REST. Every wait is bounded and polls events, not the clock."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from ocu import ardupilot
from ocu.planning.plan import Plan
from ocu.soak.service import ServiceProcess
from tests.ardupilot.conftest import SPEEDUP
from tests.service.ocu_process import wait_for

REPO = Path(__file__).resolve().parents[2]


@dataclass
class Agent:
    sysid: int
    proc: subprocess.Popen[bytes]
    log: Path

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        if not self.log.exists():
            return []
        out = []
        for line in self.log.read_text(encoding="utf-8").splitlines():
            if line.strip():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    continue  # the line being written
        return [e for e in out if kind is None or e.get("event") == kind]

    def states(self) -> list[str]:
        return [str(e["state"]) for e in self.events("state")]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@dataclass
class Stack:
    ocu: ServiceProcess
    plan: Plan
    instances: list[ardupilot.Instance]
    work: Path
    agents: dict[int, Agent] = field(default_factory=dict)  #: by sysid

    def get(self, path: str) -> Any:
        r = httpx.get(self.ocu.url + path, timeout=10)
        r.raise_for_status()
        return r.json()

    def post(self, path: str, body: dict[str, Any] | None = None) -> httpx.Response:
        return httpx.post(self.ocu.url + path, json=body or {}, headers=self.ocu.auth(), timeout=60)

    def airframe(self, sysid: int) -> dict[str, Any] | None:
        for af in self.get("/api/drones")["airframes"]:
            if af["sysid"] == sysid:
                return dict(af)
        return None

    def fleet(self) -> list[dict[str, Any]]:
        return list(self.get("/api/drones")["airframes"])

    def drone(self, d: int) -> dict[str, Any]:
        return dict(next(x for x in self.get("/api/drones")["drones"] if x["drone"] == d))

    def states(self) -> list[str]:
        """The agent state of every drone of the plan, as the OCU hears it."""
        return [
            ((x["airframe"] or {}).get("agent") or {}).get("state", "none")
            for x in self.get("/api/drones")["drones"]
        ]

    def agent_heard(self, sysid: int) -> bool:
        af = self.airframe(sysid)
        return af is not None and af["agent"]["state"] != "unknown"

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        rows = self.get("/api/events?limit=1000")
        return [e for e in rows if kind is None or e["kind"] == kind]

    def start_agent(self, inst: ardupilot.Instance, *args: str) -> Agent:
        log = self.work / f"agent_{inst.sysid}.jsonl"
        out = (self.work / f"agent_{inst.sysid}.err").open("ab")
        proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_rules", "--autopilot", inst.url(1), "--log", str(log),
             *args],
            cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip
        out.close()
        agent = Agent(inst.sysid, proc, log)
        self.agents[inst.sysid] = agent
        return agent

    def stop_agents(self) -> None:
        for a in self.agents.values():
            a.stop()

    def wait(self, what: str, check: Any, sim_s: float) -> Any:
        """Wait for ``check`` up to ``sim_s`` simulated seconds (plus slack for a busy machine)."""
        return wait_for(what, check, sim_s / SPEEDUP * 2.0 + 60.0, period=0.25)


def mission_file(config: Path, work: Path, **service: object) -> Path:
    """The mission plus a ``[service]`` for ArduCopter at :data:`SPEEDUP`."""
    settings = {"time_scale": SPEEDUP, "persistent": False, "lost_after_s": 10.0, **service}
    lines = [f"{k} = {json.dumps(v)}" for k, v in settings.items()]
    path = work / "mission.toml"
    path.write_text(
        config.read_text(encoding="utf-8") + "\n[service]\n" + "\n".join(lines) + "\n", "utf-8"
    )
    return path


@contextmanager
def ocu_on(
    instances: list[ardupilot.Instance], plan: Plan, config: Path, work: Path, **service: object
) -> Iterator[Stack]:
    """``ocu serve`` on every instance's SERIAL0 (ArduCopter opens SERIAL1/2 only once a client
    is on SERIAL0). It runs *without* ``MAVLINK20`` in its environment, as an operator's does:
    its tcp links must speak MAVLink 2 on their own."""
    ocu = ServiceProcess(
        mission_file(config, work, **service),
        work / "ocu.sqlite",
        mavlink=[i.url(0) for i in instances],
    )
    with ExitStack() as stack:
        saved = os.environ.pop("MAVLINK20", None)
        try:
            ocu.start(timeout=60)
        finally:
            if saved is not None:
                os.environ["MAVLINK20"] = saved
        stack.callback(ocu.stop)
        s = Stack(ocu, plan, instances, work)
        stack.callback(s.stop_agents)
        yield s
