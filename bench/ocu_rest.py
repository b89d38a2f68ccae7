"""Benchmark: REST latency under load with live stub drones (issue 5).

    .venv/bin/python bench/ocu_rest.py [--drones 250] [--rate 100] [--seconds 20]

Starts ``sitl`` with N vehicles streaming telemetry to a real ``ocu serve`` process (plan
with k = N; one sitl process and MAVLink link per ``--per-link`` drones, the links' system ids
told apart by ``?id_offset=``), then sends an open-loop 100 requests/s mix of GET
/api/drones, /api/coverage, /api/health and /api/plan for the given time and reports latency
percentiles.
"""

from __future__ import annotations

import argparse
import json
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

MIX = ["/api/drones", "/api/coverage", "/api/health", "/api/drones", "/api/plan"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=250)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument(
        "--per-link", type=int, default=250,
        help="drones per MAVLink link (one sitl process each; system ids are 8-bit)",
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
        sitls.append(
            subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        )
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
        latencies: list[float] = []
        errors = 0
        lock = threading.Lock()
        client = httpx.Client(timeout=5.0, limits=httpx.Limits(max_connections=32))

        def one(path: str) -> None:
            nonlocal errors
            t0 = time.perf_counter()
            try:
                ok = client.get(ocu.url + path).status_code == 200
            except httpx.HTTPError:
                ok = False
            dt = time.perf_counter() - t0
            with lock:
                latencies.append(dt)
                errors += 0 if ok else 1

        threads = []
        period = 1.0 / args.rate
        start = time.perf_counter()
        i = 0
        while time.perf_counter() - start < args.seconds:
            due = start + i * period
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            t = threading.Thread(target=one, args=(MIX[i % len(MIX)],))
            t.start()
            threads.append(t)
            i += 1
        for t in threads:
            t.join()
        client.close()
        lat = sorted(latencies)
        pct = {p: 1e3 * lat[min(len(lat) - 1, int(p / 100 * len(lat)))] for p in (50, 90, 99)}
        airframes = len(httpx.get(ocu.url + "/api/drones").json()["airframes"])
        print(
            json.dumps(
                {
                    "drones_live": airframes,
                    "links": links,
                    "requests": len(lat),
                    "errors": errors,
                    "offered_rate_per_s": args.rate,
                    "achieved_rate_per_s": len(lat) / (time.perf_counter() - start),
                    "p50_ms": pct[50],
                    "p90_ms": pct[90],
                    "p99_ms": pct[99],
                    "mean_ms": 1e3 * statistics.mean(lat),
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
