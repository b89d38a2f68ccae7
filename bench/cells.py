"""Benchmark: plans of many cells (issue 15) — planning plus the full certificate, the edit
check, and what the plan clears and covers.

    .venv/bin/python bench/cells.py [--drones 1000 10000] [--repeat 5]

A square area centred 1 km north of the maintenance site, ceiling 120 m, L = 25 m, H = 115 m,
separation 6 m and a 2 m corridor (requirement 10 m); radial pads 10 m outside each cell's
vertices. The area's side grows with the swarm so that each drone has the same room: 4 km for
1000 drones. The cell shape is the advisor's choice for 1000 drones (``ocu plan --drones``),
timed on its own; the plan and certificate are timed with that shape given, as a mission file
would give it. Edit checks: random moves of up to 20 m of random vertices of random cells.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ocu.config import MissionConfig, load_mission
from ocu.planning.plan import build_plan
from ocu.planning.tiling import advise_tiling
from ocu.safety.clearance import Clearance
from ocu.safety.edit import check_move
from ocu.summary import tiling_json

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clearance import median_s

SITE = (40.0, -74.0)
M_PER_DEG_LAT = 111_000.0


def square(side_m: float) -> dict[str, Any]:
    """A GeoJSON square of ``side_m`` centred 1 km north of the site."""
    lat0 = SITE[0] + (1000.0 + side_m / 2) / M_PER_DEG_LAT
    dlat = side_m / 2 / M_PER_DEG_LAT
    dlon = dlat / math.cos(math.radians(lat0))
    ring = [
        [SITE[1] - dlon, lat0 - dlat], [SITE[1] + dlon, lat0 - dlat],
        [SITE[1] + dlon, lat0 + dlat], [SITE[1] - dlon, lat0 + dlat], [SITE[1] - dlon, lat0 - dlat],
    ]  # fmt: skip
    return {"type": "Polygon", "coordinates": [ring]}


def mission(swarm: int, **cells: Any) -> MissionConfig:
    side = 4000.0 * math.sqrt(swarm / 1000.0)
    values: dict[str, Any] = {
        "k": cells.pop("k", 3), "n": cells.pop("n", 6),
        "site": {"lat": SITE[0], "lon": SITE[1]}, "area.polygon_geojson": square(side),
        "low_m": 25.0, "high_m": 115.0, "ceiling_m": 120.0, "separation_m": 6.0,
        "corridor_m": 2.0, "reach_m": 20_000.0, "pads.offset_m": 10.0,
    }  # fmt: skip
    values |= {f"cells.{k}": v for k, v in cells.items()}
    return load_mission(None, values)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, nargs="+", default=[1000, 10_000])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--edits", type=int, default=300)
    args = ap.parse_args()
    base = mission(1000, drones=3, radius_m=50.0).model_copy(update={"cells": None})
    t0 = time.perf_counter()
    advice = advise_tiling(base, 1000)
    choose_s = time.perf_counter() - t0
    chosen = advice.chosen
    assert chosen is not None, advice.words()
    out: dict[str, Any] = {"advisor": advice.words(), "advisor_s": round(choose_s, 3)}
    for drones in args.drones:
        cfg = mission(drones, k=chosen.k, n=chosen.n, drones=drones, radius_m=chosen.radius_m)
        plan_s = median_s(lambda cfg=cfg: Clearance.build(build_plan(cfg)).report(), args.repeat)
        plan = build_plan(cfg)
        cert = Clearance.build(plan)
        report = cert.report()
        rng = np.random.default_rng(7)
        times = []
        for _ in range(args.edits):
            c = int(rng.integers(len(plan.cells)))
            j = int(rng.integers(plan.cells[c].n))
            xy = plan.cells[c].xy[j] + rng.uniform(-20, 20, 2)
            lat, lon, _ = plan.frame.to_geodetic(np.array([xy[0], xy[1], 0.0]))
            t1 = time.perf_counter()
            check_move(cert, cell=c, vertex=j, lat=float(lat), lon=float(lon))
            times.append(time.perf_counter() - t1)
        tiling = tiling_json(plan)
        assert tiling is not None
        out[str(drones)] = {
            "cells": len(plan.cells), "area_side_m": round(4000.0 * math.sqrt(drones / 1000), 1),
            "plan_and_certificate_s": round(plan_s, 4), "min_clearance_m": round(report.min_m, 3),
            "circulation_m": round(report.circulation_min_m, 3),
            "access_m": round(report.access_min_m, 3), "pads_m": round(report.pads_min_m, 3),
            "requirement_m": report.requirement_m, "ok": report.ok, "method": report.method,
            "pitch_m": round(tiling["pitch_m"], 1), "gap_m": round(tiling["gap_m"], 1),
            "coverage_share_100m": round(tiling["coverage"]["share"], 4),
            "edit_check_median_ms": round(1000 * statistics.median(times), 3),
            "edit_check_p90_ms": round(1000 * float(np.percentile(times, 90)), 3),
        }  # fmt: skip
        print(json.dumps({str(drones): out[str(drones)]}), flush=True)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
