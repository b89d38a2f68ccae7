"""Benchmark: telemetry ingest of the OCU, UDP socket -> parse -> fleet state (issue 5).

    .venv/bin/python bench/ocu_ingest.py [--vehicles 250] [--seconds 5]

A sender process (the other core) replays pre-packed telemetry of many vehicles (HEARTBEAT,
GLOBAL_POSITION_INT, GPS_RAW_INT, SYS_STATUS, BATTERY_STATUS at ArduCopter-like proportions)
as fast as the receiver drains it; the OCU side is the real Endpoint + Fleet on one thread.
For reference, the same run measures pymavlink's bare ``parse_buffer`` on the same bytes, and
the cost of :meth:`Endpoint.feed` per message with no socket (best of five passes: the
steadiest figure on a noisy machine).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import socket
import time

from ocu.fleet.fleet import Fleet
from ocu.link.endpoint import Endpoint, new_mavlink


def packets(vehicles: int) -> list[bytes]:
    """One second of telemetry per vehicle, each message its own packet."""
    out: list[bytes] = []
    for sysid in range(1, vehicles + 1):
        mav = new_mavlink(sysid % 254 + 1, 1)
        msgs = [mav.heartbeat_encode(2, 3, 129, 4, 4)]
        for i in range(4):
            msgs.append(
                mav.global_position_int_encode(
                    i * 250, 400000000 + i, -740000000, 30000, 30000, 100, 0, 0, 9000
                )
            )
        msgs += [
            mav.gps_raw_int_encode(0, 3, 400000000, -740000000, 30000, 100, 100, 0, 0, 10)
            for _ in range(2)
        ]
        msgs += [
            mav.sys_status_encode(0, 0, 0, 500, 16000, 1000, 80, 0, 0, 0, 0, 0, 0) for _ in range(2)
        ]
        msgs.append(mav.battery_status_encode(0, 0, 0, 3000, [4000] * 10, 1000, 500, 300, 80))
        out += [bytes(m.pack(mav)) for m in msgs]
    return out


def _sender(port: int, data: list[bytes], seconds: float, batch: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    deadline = time.monotonic() + seconds
    addr = ("127.0.0.1", port)
    i = 0
    while time.monotonic() < deadline:
        for _ in range(batch):
            with contextlib.suppress(OSError):
                s.sendto(data[i % len(data)], addr)
            i += 1
        time.sleep(0)


def bare_parse_rate(data: list[bytes], repeat: int = 20) -> float:
    blob = b"".join(data)
    mav = new_mavlink(255, 190)
    t0 = time.perf_counter()
    count = 0
    for _ in range(repeat):
        msgs = mav.parse_buffer(blob)
        count += len(msgs or [])
    return count / (time.perf_counter() - t0)


def feed_cost_us(data: list[bytes], repeat: int = 5) -> float:
    """Microseconds per message of Endpoint.feed into a Fleet, no socket (best pass)."""
    fleet = Fleet(lost_after_s=5.0)
    ep = Endpoint(
        "memory:feed", source_system=255, source_component=190,
        handler=lambda m, e: fleet.handle(m),
    )  # fmt: skip
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for d in data:
            ep.feed(d, None)
        best = min(best, (time.perf_counter() - t0) / len(data))
    return 1e6 * best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=250)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    data = packets(args.vehicles)
    bare = bare_parse_rate(data)
    feed_us = feed_cost_us(data)
    fleet = Fleet(lost_after_s=5.0)
    ep = Endpoint(
        "udpin:127.0.0.1:0",
        source_system=255,
        source_component=190,
        handler=lambda m, e: fleet.handle(m),
    )
    port = ep.local_port
    assert port is not None
    ep.start()
    proc = mp.Process(target=_sender, args=(port, data, args.seconds + 1.0, 64))
    proc.start()
    time.sleep(0.5)
    c0, t0 = fleet.messages, time.perf_counter()
    cpu0 = time.process_time()
    time.sleep(args.seconds)
    c1, t1 = fleet.messages, time.perf_counter()
    cpu1 = time.process_time()
    proc.join()
    ep.close()
    rate = (c1 - c0) / (t1 - t0)
    print(
        json.dumps(
            {
                "vehicles": args.vehicles,
                "airframes_tracked": len(fleet.airframes),
                "bare_parse_buffer_msgs_per_s": round(bare),
                "ingest_msgs_per_s": round(rate),
                "ingest_over_bare": round(rate / bare, 3),
                "feed_us_per_msg": round(feed_us, 2),
                "receiver_cpu_cores": round((cpu1 - cpu0) / (t1 - t0), 2),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
