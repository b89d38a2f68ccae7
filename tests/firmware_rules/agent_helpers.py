"""Helpers of the agent suite: a real plan and its table, ``python -m sitl`` and
``python -m firmware_rules`` subprocesses, flight logs, and what the rules say each drone flies.
Every wait is bounded; every process started here is ended here, by its own handle."""

from __future__ import annotations

import json
import os
import random
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent_ocu import TinyOcu
from pymavlink.dialects.v20 import ardupilotmega as M

from firmware_rules import Level, Waypoint, cycle
from ocu.config import MissionConfig, load_mission
from ocu.planning.plan import Plan, build_plan
from ocu.planning.waypoint_table import WaypointTable, waypoint_table

REPO = Path(__file__).resolve().parents[2]
SITE = (47.397742, 8.545594)
SITE_AMSL = 488.0
SPEEDUP = 25.0
PORTS = (31000, 33990)


def mission(**overrides: Any) -> MissionConfig:
    """G_6(1,2) on a 60 m circle north of the site, L = 20 m, H = 40 m, radial pads."""
    values: dict[str, Any] = {
        "k": 3, "n": 6, "site.lat": SITE[0], "site.lon": SITE[1],
        "area.center.lat": SITE[0] + 0.0009, "area.center.lon": SITE[1], "area.radius_m": 60.0,
        "low_m": 20.0, "high_m": 40.0, "pads.offset_m": 20.0,
    }  # fmt: skip
    values.update(overrides)
    return load_mission(None, values)


def plan_and_table(**overrides: Any) -> tuple[Plan, WaypointTable]:
    plan = build_plan(mission(**overrides))
    return plan, waypoint_table(plan)


def table_items(table: WaypointTable, target: int) -> list[Any]:
    """The table as MISSION_ITEM_INT messages to (target, 191), in the documented frames."""
    out = []
    for it in table.items:
        frame = M.MAV_FRAME_GLOBAL if it.seq == 0 else M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        msg = M.MAVLink_mission_item_int_message(
            target, M.MAV_COMP_ID_ONBOARD_COMPUTER, it.seq, frame, M.MAV_CMD_NAV_WAYPOINT,
            0, 1, 0, 0, 0, 0, round(it.lat * 1e7), round(it.lon * 1e7), it.alt, 0,
        )  # fmt: skip
        out.append(msg)
    return out


def vehicle_entries(
    table: WaypointTable, pads: Sequence[int], **extra: Any
) -> list[dict[str, Any]]:
    """sitl vehicle entries: vehicle v stands on the pad of drone ``pads[v]``."""
    out = []
    for v, g in enumerate(pads):
        pad = table.items[table.pad_seq(g)]
        entry: dict[str, Any] = {"home": [pad.lat, pad.lon, SITE_AMSL], "gps_fix_delay": 1.0}
        entry.update({k: val[v] for k, val in extra.items()})
        out.append(entry)
    return out


# ------------------------------------------------------------------------------ the rules
def expected_arrivals(table: WaypointTable, drone: int, k: int, n: int, rounds: int) -> list[int]:
    """Table seqs drone ``drone`` reaches flying ``rounds`` rounds by rules 1-5: i^1, the
    cycle ``rounds`` times back to i^1, then its pad."""
    route = cycle(drone_id=drone, k=k, n=n)

    def seq(w: Waypoint) -> int:
        return table.low_seq(w.vertex) if w.level is Level.LOW else table.high_seq(w.vertex)

    loop = [seq(w) for w in route[1:]] + [seq(route[0])]
    return [seq(route[0]), *loop * rounds, table.pad_seq(drone)]


# --------------------------------------------------------------------------- processes
def free_base(vehicles: int) -> int:
    """A base port in 31000-33990 whose GCS/companion ports are free right now."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(PORTS[0], PORTS[1] - 10 * vehicles) // 10 * 10
        socks: list[socket.socket] = []
        try:
            for i in range(vehicles):
                for j in (0, 1, 5):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + 10 * i + j))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range in 31000-33990")


@dataclass
class Sitl:
    proc: subprocess.Popen[bytes]
    records: list[dict[str, Any]]
    control_port: int

    def port(self, index: int, link: str = "gcs") -> int:
        return int(self.records[index][f"{link}_port"])

    def sysid(self, index: int) -> int:
        return int(self.records[index]["sysid"])

    def control(self, **request: Any) -> Any:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.settimeout(3.0)
            request.setdefault("id", 1)
            sock.sendto(json.dumps(request).encode(), ("127.0.0.1", self.control_port))
            reply = json.loads(sock.recv(1 << 20))
        finally:
            sock.close()
        assert reply["ok"], reply.get("error")
        return reply["result"]


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


@contextmanager
def sitl_process(
    entries: list[dict[str, Any]], tmp: Path, *, speedup: float = SPEEDUP
) -> Iterator[Sitl]:
    cfg = tmp / "sitl.json"
    cfg.write_text(json.dumps({"vehicle": entries}))
    base = free_base(len(entries))
    control = base + 5
    args = [
        sys.executable, "-m", "sitl", "--config", str(cfg), "--base-port", str(base),
        "--speedup", str(speedup), "--control-port", str(control),
    ]  # fmt: skip
    err = (tmp / "sitl.log").open("wb")
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=err)
    try:
        records: list[dict[str, Any]] = []
        assert proc.stdout is not None
        fd, buf = proc.stdout.fileno(), b""
        deadline = time.monotonic() + 20.0
        while len(records) < len(entries):
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                raise RuntimeError(f"sitl did not start: {(tmp / 'sitl.log').read_text()[-2000:]}")
            if select.select([fd], [], [], left)[0]:
                buf += os.read(fd, 1 << 16)
                *lines, buf = buf.split(b"\n")
                records += [json.loads(line) for line in lines if line.strip()]
        yield Sitl(proc, records, control)
    finally:
        _stop(proc)
        err.close()


@dataclass
class AgentProc:
    proc: subprocess.Popen[bytes]
    log: Path

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        if not self.log.exists():
            return []
        out = [json.loads(line) for line in self.log.read_text().splitlines() if line.strip()]
        return [e for e in out if kind is None or e["event"] == kind]

    def arrivals(self) -> list[int]:
        return [int(e["seq"]) for e in self.events("arrived")]


@contextmanager
def agent_process(url: str, tmp: Path, name: str, *args: str) -> Iterator[AgentProc]:
    """``python -m firmware_rules --autopilot URL --log TMP/NAME.jsonl ARGS...``, stderr in
    ``TMP/NAME.err``; ended (SIGTERM, then SIGKILL) on exit."""
    log = tmp / f"{name}.jsonl"
    with (tmp / f"{name}.err").open("wb") as err:
        cmd = [sys.executable, "-m", "firmware_rules", "--autopilot", url, "--log", str(log)]
        proc = subprocess.Popen([*cmd, *args], cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
        try:
            yield AgentProc(proc, log)
        finally:
            _stop(proc)


@contextmanager
def agent_processes(
    sitl: Sitl,
    ids: Sequence[int | None],
    tmp: Path,
    *,
    params: dict[str, float] | None = None,
    signing_key: Path | None = None,
) -> Iterator[list[AgentProc]]:
    """One ``python -m firmware_rules`` per vehicle, on its companion link (ID None: no
    ``--id``, the OCU sets SWARM_ID; ``signing_key``: a key file for ``--signing-key``)."""
    cfg = tmp / "agent.json"
    cfg.write_text(json.dumps(params or {}))
    with ExitStack() as stack:
        agents = []
        for v, swarm_id in enumerate(ids):
            args = ["--config", str(cfg)]
            if swarm_id is not None:
                args += ["--id", str(swarm_id)]
            if signing_key is not None:
                args += ["--signing-key", str(signing_key)]
            url = f"udpout:127.0.0.1:{sitl.port(v, 'companion')}"
            agents.append(stack.enter_context(agent_process(url, tmp, f"agent{v}", *args)))
        yield agents


@contextmanager
def ocus(sitl: Sitl, count: int) -> Iterator[list[TinyOcu]]:
    with ExitStack() as stack:
        out = []
        for v in range(count):
            o = TinyOcu(sitl.port(v), sitl.sysid(v))
            stack.callback(o.close)
            out.append(o)
        yield out


def wait_until(pred: Any, timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


# ------------------------------------------------------------------------------ bridges
@contextmanager
def bridge(kind: str, companion_port: int) -> Iterator[str]:
    """Put a ``tcp:`` server or a ``udpin:`` peer in front of a vehicle's companion UDP port;
    yields the connection string the agent should use. Bytes are relayed unchanged."""
    import selectors
    import threading

    up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    up.bind(("127.0.0.1", 0))
    stub = ("127.0.0.1", companion_port)
    up.sendto(b"\x00", stub)  # any datagram makes the vehicle's endpoint talk to us
    stop = threading.Event()
    if kind == "tcp":
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        url = f"tcp:127.0.0.1:{server.getsockname()[1]}"
    else:
        server = None
        agent_port = free_base(1)
        url = f"udpin:127.0.0.1:{agent_port}"

    def relay() -> None:
        sel = selectors.DefaultSelector()
        sel.register(up, selectors.EVENT_READ)
        conn: socket.socket | None = None
        if server is not None:
            sel.register(server, selectors.EVENT_READ)
        while not stop.is_set():
            for key, _ in sel.select(0.05):
                if key.fileobj is server:
                    conn, _addr = server.accept()
                    sel.register(conn, selectors.EVENT_READ)
                elif key.fileobj is up:
                    data, addr = up.recvfrom(65536)
                    if addr == stub and server is None:
                        up.sendto(data, ("127.0.0.1", agent_port))
                    elif addr == stub and conn is not None:
                        conn.sendall(data)
                    elif addr != stub:
                        up.sendto(data, stub)  # from the udpin agent
                else:
                    data = conn.recv(65536) if conn is not None else b""
                    if data:
                        up.sendto(data, stub)
        if conn is not None:
            conn.close()

    thread = threading.Thread(target=relay, daemon=True)
    thread.start()
    try:
        yield url
    finally:
        stop.set()
        thread.join(2.0)
        up.close()
        if server is not None:
            server.close()
