"""Benchmark: N drones behind one telemetry radio, the OCU fitting its requests to the budget.

    .venv/bin/python bench/link_budget.py --drones 22 --bytes-per-s 7200 --seconds 20
    .venv/bin/python bench/link_budget.py --drones 100 --bytes-per-s 7200 --seconds 20

The stand-in (``python -m sitl``, its own process) puts every vehicle behind one radio of the
link model (``sitl/_radio.py``: ``--bytes-per-s`` of air time shared by both directions,
20 ms + up to 5 ms latency, a 4 kB queue); the OCU's link hub, fleet and telemetry rates
(``ocu/service/telemetry.py``) sit on the radio's shared port with ``?budget=`` the same figure,
as ``ocu serve`` does. These vehicles have no onboard agents, so the plan counts none
(``agent_report_s=None``; with agents a 57.6 kbit/s radio carries 17, see README). Figures, over
``--seconds`` of simulated time once the rates have settled: the radio's own air-time load
(the stand-in's measure), positions received per drone per simulated second (min, median), the
radio's queue drops, the plan (fits, most airframes) and whether the OCU raised its link alarm.
Not a test.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from ocu.fleet.fleet import Fleet  # noqa: E402
from ocu.link.hub import LinkHub  # noqa: E402
from ocu.service.telemetry import STATUS_STREAMS, STATUS_WANTS, TelemetryRates  # noqa: E402

POS = 33  # GLOBAL_POSITION_INT


def _control(port: int, **req: object) -> Any:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(5)
        s.sendto(json.dumps(req).encode(), ("127.0.0.1", port))
        reply = json.loads(s.recv(65536))
    assert reply["ok"], reply
    return reply["result"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--drones", type=int, default=22)
    ap.add_argument("--bytes-per-s", type=float, default=7200.0)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--settle", type=float, default=25.0, help="seconds before measuring")
    args = ap.parse_args()
    radio = f"bytes_per_s={args.bytes_per_s:g},latency_ms=20,jitter_ms=5,queue_bytes=4096"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--vehicles", str(args.drones), "--home",
         "47.397742,8.545594,488", "--base-port", "0", "--shared-gcs-port", "0",
         "--control-port", "0", "--radio", radio],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        records = [json.loads(proc.stdout.readline()) for _ in range(args.drones)]
        shared, control = records[0]["shared_gcs_port"], records[0]["control_port"]
        hub = LinkHub([f"udpout:127.0.0.1:{shared}?budget={args.bytes_per_s:g}"]).start()
        fleet = Fleet(lost_after_s=1e9)
        hub.add_listener(fleet.handle)
        positions: Counter[int] = Counter()
        hub.add_listener(lambda m, s: positions.update((s,)) if m.get_msgId() == POS else None)
        rates = TelemetryRates(hub=hub, fleet=fleet, streams=STATUS_STREAMS, wants=STATUS_WANTS,
                               agent_report_s=None)  # fmt: skip
        stop = threading.Event()

        def tick() -> None:
            while not stop.wait(0.25):
                rates.tick()

        ticker = threading.Thread(target=tick, daemon=True)
        ticker.start()
        try:
            time.sleep(args.settle)

            def sample() -> tuple[float, float, Counter[int]]:
                sim = float(_control(control, cmd="ping")["sim_time"])
                return sim, float(_control(control, cmd="radio")[0]["air_s"]), Counter(positions)

            s0, a0, p0 = sample()
            drops0 = int(_control(control, cmd="radio")[0]["queue_drops"])
            time.sleep(args.seconds)
            s1, a1, p1 = sample()
            drops1 = int(_control(control, cmd="radio")[0]["queue_drops"])
            span = s1 - s0
            per = sorted((p1[s] - p0[s]) / span for s in range(1, args.drones + 1))
            (link,) = rates.links()
            print(json.dumps({
                "drones": args.drones, "bytes_per_s": args.bytes_per_s, "sim_s": round(span, 1),
                "radio_load": round((a1 - a0) / span, 3),
                "positions_hz_min": round(per[0], 2),
                "positions_hz_median": round(statistics.median(per), 2),
                "queue_drops": drops1 - drops0,
                "ocu_measured_load": link["load"], "link_alarm": link["saturated"],
                "plan": link["plan"],
            }, indent=2))  # fmt: skip
        finally:
            stop.set()
            ticker.join(5)
            hub.close()
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    main()
