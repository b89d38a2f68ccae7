"""Benchmark: waypoint-table push (issue 5).

    .venv/bin/python bench/ocu_push.py [--drones 100] [--repeat 5] [--latency-ms 20]

1. The plan's table to one stub vehicle: the OCU's upload, and upload + read-back verification,
   against MAVSDK's ``mission_raw.upload_mission`` of the same items to the same vehicle.
2. The same table to ``--drones`` stub vehicles at once (one thread per drone, as the service
   does), against the time for one; with ``--latency-ms``, each vehicle behind a radio of its
   own with that one-way latency (the stand-in's link model, ``sitl/_radio.py``): a push is
   then latency-bound, as over a real radio, and pushes to many vehicles should overlap.
Tables: the example plan (k=4, n=8: 21 items) and a k=100, n=200 plan (501 items).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from ocu.config import load_mission
from ocu.demo import free_block, free_udp_ports
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, push_and_verify, upload
from ocu.planning.plan import build_plan
from ocu.planning.waypoint_table import waypoint_table


def table(k: int, n: int, radius: float) -> list[Item]:
    cfg = load_mission(
        None,
        {
            "k": k,
            "n": n,
            "site": {"lat": 40.0, "lon": -74.0},
            "area.center": {"lat": 40.004, "lon": -74.0},
            "area.radius_m": radius,
            "low_m": 30.0,
            "high_m": 110.0,
        },
    )
    t = waypoint_table(build_plan(cfg))
    return [Item(seq=i.seq, lat=i.lat, lon=i.lon, alt=i.alt) for i in t.items]


@contextlib.contextmanager
def sitl_process(args: list[str], vehicles: int) -> Iterator[None]:
    """The stand-in as its own process, as a real vehicle is (no GIL shared with the OCU)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", *args], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
    )
    try:
        assert proc.stdout is not None
        for _ in range(vehicles):
            proc.stdout.readline()
        yield
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def median_time(fn: Any, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def mavsdk_upload_time(port: int, items: list[Item], repeat: int) -> float | None:
    try:
        import mavsdk
        from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    except ImportError:
        return None
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(cfg)
    try:
        sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        deadline = time.monotonic() + 15
        system = None
        while system is None and time.monotonic() < deadline:
            found = [s for s in sdk.get_systems() if s.has_autopilot() and s.is_connected()]
            system = found[0] if found else None
            time.sleep(0.05)
        if system is None:
            return None
        mr = MissionRaw(system)
        raw = [
            MissionItem(
                it.seq,
                it.frame,
                it.command,
                int(it.seq == 0),
                1,
                0,
                0,
                0,
                0,
                round(it.lat * 1e7),
                round(it.lon * 1e7),
                float(it.alt),
                0,
            )
            for it in items
        ]
        return median_time(lambda: mr.upload_mission(raw), repeat)
    finally:
        sdk.destroy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drones", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--latency-ms", type=float, default=0.0, help="one-way, part 2 only")
    ap.add_argument("--skip-mavsdk", action="store_true", help="part 2 only")
    args = ap.parse_args()
    small, large = table(4, 8, 250.0), table(100, 200, 2000.0)
    result: dict[str, Any] = {"items_small": len(small), "items_large": len(large)}
    if not args.skip_mavsdk:
        part_one(args, small, large, result)
    part_two(args, small, result)
    print(json.dumps(result, indent=2))


def part_one(args: Any, small: list[Item], large: list[Item], result: dict[str, Any]) -> None:
    base = free_block(20)
    with sitl_process(["--vehicles", "2", "--home", "40.0,-74.0", "--base-port", str(base)], 2):
        hub = LinkHub([f"udpout:127.0.0.1:{base}"]).start()
        try:
            time.sleep(1.0)
            for name, items in (("small", small), ("large", large)):
                result[f"ocu_upload_{name}_s"] = median_time(
                    lambda it=items: upload(hub, 1, 1, it), args.repeat
                )
                result[f"ocu_upload_verify_{name}_s"] = median_time(
                    lambda it=items: push_and_verify(hub, 1, 1, it, home_replaced=True), args.repeat
                )
                result[f"mavsdk_upload_{name}_s"] = mavsdk_upload_time(
                    base + 10, items, args.repeat
                )
        finally:
            hub.close()


def part_two(args: Any, small: list[Item], result: dict[str, Any]) -> None:
    (out,) = free_udp_ports(1)
    base = free_block(10 * args.drones)
    radio = (
        [] if not args.latency_ms else ["--radio", f"latency_ms={args.latency_ms:g},per_radio=1"]
    )
    with sitl_process(
        [
            *radio,
            "--vehicles",
            str(args.drones),
            "--home",
            "40.0,-74.0",
            "--base-port",
            str(base),
            "--out",
            f"127.0.0.1:{out}",
        ],
        args.drones,
    ):
        hub = LinkHub([f"udpin:127.0.0.1:{out}"]).start()
        try:
            deadline = time.monotonic() + 20
            while len(hub.systems()) < args.drones and time.monotonic() < deadline:
                time.sleep(0.1)
            sysids = hub.systems()[: args.drones]
            one = median_time(
                lambda: push_and_verify(hub, sysids[0], 1, small, home_replaced=True), args.repeat
            )
            with ThreadPoolExecutor(max_workers=len(sysids)) as pool:

                def all_at_once() -> None:
                    list(
                        pool.map(
                            lambda s: push_and_verify(hub, s, 1, small, home_replaced=True), sysids
                        )
                    )

                many = median_time(all_at_once, max(2, args.repeat // 2))
            result.update(
                {
                    "latency_ms": args.latency_ms,
                    "drones": len(sysids),
                    "push_verify_one_s": one,
                    f"push_verify_{len(sysids)}_at_once_s": many,
                    "many_over_one": many / one,
                }
            )
        finally:
            hub.close()


if __name__ == "__main__":
    main()
