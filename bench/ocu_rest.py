"""Benchmark: REST latency under load with live stub drones (issue 5).

    .venv/bin/python bench/ocu_rest.py [--drones 250] [--rate 100] [--seconds 20]

Starts ``sitl`` with N vehicles streaming telemetry to a real ``ocu serve`` process (plan
with k = N; one sitl process and MAVLink link per ``--per-link`` drones, the links' system ids
told apart by ``?id_offset=``), then sends an open-loop 100 requests/s mix of GET
/api/drones, /api/coverage, /api/health and /api/plan for the given time and reports latency
percentiles (once every airframe has its preflight verdict: the steady state after start-up;
how long that took is reported too), with the telemetry rate the OCU took in meanwhile (so a
figure is never bought by less load).

``--sitl-nice N`` runs the stand-in vehicles at niceness N. In the field they are other
computers; here they share this machine's two cores with the OCU, and the scheduler's slices
between the processes are part of the tail measured. The default 0 measures them as equals,
like every figure in bench/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ocu.demo import free_block, free_udp_ports
from tests.service.ocu_process import OcuProcess

TICKS = os.sysconf("SC_CLK_TCK")
CONNECTIONS = 16  #: keep-alive connections, like a few pages and tools at once
MIX = ["/api/drones", "/api/coverage", "/api/health", "/api/drones", "/api/plan"]


class _Connection:
    """A keep-alive HTTP/1.1 connection that reads each answer whole (gzip accepted, as a
    browser does) and decodes nothing: the client must not take the cores it measures."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30)
        self.buf = b""

    def get(self, path: str) -> int:
        self.sock.sendall(
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept-Encoding: gzip\r\n\r\n".encode()
        )
        while b"\r\n\r\n" not in self.buf:
            self._more()
        head, _, self.buf = self.buf.partition(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        length = next(
            int(v) for k, _, v in (x.partition(":") for x in lines) if k.lower() == "content-length"
        )
        while len(self.buf) < length:
            self._more()
        self.buf = self.buf[length:]
        return int(lines[0].split()[1])

    def _more(self) -> None:
        data = self.sock.recv(1 << 20)
        if not data:
            raise ConnectionError("the OCU closed the connection")
        self.buf += data

    def close(self) -> None:
        self.sock.close()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=250)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument(
        "--per-link", type=int, default=250,
        help="drones per MAVLink link (one sitl process each; system ids are 8-bit)",
    )  # fmt: skip
    ap.add_argument(
        "--sitl-nice", type=int, default=0,
        help="niceness of the stand-in processes (they stand for other machines; 0: equals)",
    )  # fmt: skip
    args = ap.parse_args()
    if not 1 <= args.per_link <= 254:
        ap.error("--per-link must be within 1..254 (MAVLink system ids are 8-bit)")
    work = Path(tempfile.mkdtemp(prefix="ocu-rest-"))
    k = args.drones
    links = -(-k // args.per_link)
    outs = free_udp_ports(links)
    base = free_block(10 * k)  # one block: blocks asked for one by one could overlap
    sitls = []
    for j in range(links):
        count = min(args.per_link, k - j * args.per_link)
        command = [sys.executable, "-m", "sitl", "--vehicles", str(count)]
        command += ["--home", f"{40.0 + 0.01 * j},-74.0"]  # each radio's drones at their site
        command += ["--base-port", str(base + 10 * args.per_link * j)]
        command += ["--out", f"127.0.0.1:{outs[j]}"]
        nice = (lambda: os.nice(args.sitl_nice)) if args.sitl_nice else None
        quiet = subprocess.DEVNULL
        sitls.append(subprocess.Popen(command, stdout=quiet, stderr=quiet, preexec_fn=nice))
    # link j carries system ids 1..count; on the OCU they are airframes 1000 j + sysid
    bound = "".join(
        f'"{g}" = {1000 * (g // args.per_link) + g % args.per_link + 1}\n' for g in range(k)
    )
    config = work / "mission.toml"
    config.write_text(
        f"[mission]\nk = {k}\nn = {2 * k}\nlow_m = 20.0\nhigh_m = 110.0\n"
        "site = { lat = 40.0, lon = -74.0 }\n"
        "[mission.area]\ncenter = { lat = 40.01, lon = -74.0 }\nradius_m = 800.0\n"
        f"[service.airframes]\n{bound}"
    )
    mavlink = [f"udpin:127.0.0.1:{outs[j]}?id_offset={1000 * j}" for j in range(links)]
    ocu = OcuProcess(config, work / "ocu.sqlite", mavlink=mavlink)
    try:
        ocu.start(timeout=60)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            n = len(httpx.get(ocu.url + "/api/drones").json()["airframes"])
            if n >= args.drones:
                break
            time.sleep(0.5)
        heard = time.monotonic()
        deadline = heard + 600  # start-up ends with every airframe's preflight verdict
        while time.monotonic() < deadline:
            verdicts = httpx.get(ocu.url + "/api/preflight").json()["airframes"]
            if sum(v["state"] in ("passed", "corrected") for v in verdicts.values()) >= k:
                break
            time.sleep(0.5)
        preflight_s = time.monotonic() - heard
        latencies: list[float] = []
        by_path: dict[str, list[float]] = {p: [] for p in MIX}
        errors = 0
        lock = threading.Lock()
        todo: queue.Queue[tuple[float, str] | None] = queue.Queue()

        def worker() -> None:
            """One keep-alive connection, as a browser holds one; latency counts from when
            the request was due, so a request that waited for a free connection says so."""
            nonlocal errors
            try:
                conn = _Connection(ocu.port)
                for path in MIX:  # warm-up, not counted: connected, each document made once
                    conn.get(path)
            except Exception:
                ready.abort()  # the run cannot be measured: stop, do not hang
                raise
            ready.wait()
            while (job := todo.get()) is not None:
                due, path = job
                try:
                    ok = conn.get(path) == 200
                except OSError:
                    ok = False
                    conn = _Connection(ocu.port)
                dt = time.perf_counter() - due
                with lock:
                    latencies.append(dt)
                    by_path[path].append(dt)
                    errors += 0 if ok else 1
            conn.close()

        ready = threading.Barrier(CONNECTIONS + 1, timeout=120)
        workers = [threading.Thread(target=worker) for _ in range(CONNECTIONS)]
        for w in workers:
            w.start()
        ready.wait()
        period = 1.0 / args.rate
        assert ocu.proc is not None
        ocu_pid = ocu.proc.pid
        ocu_cpu0 = _cpu_seconds(ocu_pid)
        sitl_cpu0 = sum(_cpu_seconds(p.pid) for p in sitls)
        client_cpu0 = time.process_time()
        heard0 = httpx.get(ocu.url + "/api/health").json()["messages"]
        start = time.perf_counter()
        i = 0
        while time.perf_counter() - start < args.seconds:
            due = start + i * period
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            todo.put((due, MIX[i % len(MIX)]))
            i += 1
        for _ in workers:
            todo.put(None)
        for w in workers:
            w.join()
        lat = sorted(latencies)
        pct = {p: 1e3 * lat[min(len(lat) - 1, int(p / 100 * len(lat)))] for p in (50, 90, 99)}
        cpu = {"ocu": _cpu_seconds(ocu_pid) - ocu_cpu0}
        cpu["sitl"] = sum(_cpu_seconds(p.pid) for p in sitls) - sitl_cpu0
        cpu["client"] = time.process_time() - client_cpu0
        took = time.perf_counter() - start
        heard = httpx.get(ocu.url + "/api/health").json()["messages"] - heard0
        doc = httpx.get(ocu.url + "/api/drones")
        airframes = len(doc.json()["airframes"])
        print(
            json.dumps(
                {
                    "drones_live": airframes,
                    "preflight_all_s": round(preflight_s, 1),
                    "links": links,
                    "requests": len(lat),
                    "errors": errors,
                    "offered_rate_per_s": args.rate,
                    "achieved_rate_per_s": len(lat) / (time.perf_counter() - start),
                    "p50_ms": pct[50],
                    "p90_ms": pct[90],
                    "p99_ms": pct[99],
                    "mean_ms": 1e3 * statistics.mean(lat),
                    "p99_ms_by_path": {
                        p: round(1e3 * sorted(v)[int(0.99 * (len(v) - 1))], 1)
                        for p, v in by_path.items()
                    },
                    "telemetry_msgs_per_s": round(heard / (time.perf_counter() - start)),
                    "sitl_nice": args.sitl_nice,
                    "drones_document_kib": round(len(doc.content) / 1024, 1),
                    "cpu_cores": {k: round(v / took, 2) for k, v in cpu.items()},
                },
                indent=2,
            )
        )
    finally:
        ocu.stop()
        for sitl in sitls:
            sitl.terminate()
        for sitl in sitls:
            sitl.wait(timeout=10)


if __name__ == "__main__":
    main()
