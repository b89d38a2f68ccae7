"""Benchmark: clearance certificate and edit check at scale (issue 2).

    .venv/bin/python bench/clearance.py [--k 1000] [--n 2000] [--repeat 7]

Prints medians of: the full certificate of an evenly spaced plan (symmetric path), the general
blocked all-pairs search over the same legs, a straightforward vectorised all-pairs for
reference, the incremental vertex edit check, and the peak memory of the full certificate
(measured in a child process so it is not polluted by the other runs).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np

from ocu.config import load_mission
from ocu.planning.plan import Plan, build_plan
from ocu.safety.clearance import Clearance
from ocu.safety.edit import check_move
from ocu.safety.nearset import PairClass
from ocu.safety.search import all_pairs_near


def make_plan(k: int, n: int, **extra: float) -> Plan:
    """The benchmarks' plan: k drones over G_n(1, k-1), radius 1 km, H - L = 50 m."""
    cfg = load_mission(
        None,
        {
            "k": k,
            "n": n,
            "site": {"lat": 40.0, "lon": -74.0},
            "area.center": {"lat": 40.012, "lon": -74.0},
            "area.radius_m": 1000.0,
            "low_m": 20.0,
            "high_m": 70.0,
            "ceiling_m": 120.0,
            **extra,
        },
    )
    return build_plan(cfg)


def median_s(fn: object, repeat: int) -> float:
    assert callable(fn)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def naive_all_pairs(plan: Plan, chunk: int = 200_000) -> float:
    """Every pair, Ericson's algorithm vectorised in chunks: the reference cost."""
    legs = plan.legs
    circ = legs.indices(legs.circulation)
    i, j = np.triu_indices(circ.size, k=1)
    keep = legs.owner[i] != legs.owner[j]
    i, j = i[keep], j[keep]
    kernel = Clearance.build(plan).kernel
    best = np.inf
    for s in range(0, i.size, chunk):
        d, _, _ = kernel.exact(i[s : s + chunk], j[s : s + chunk])
        best = min(best, float(d.min()))
    return best


def peak_memory(k: int, n: int, what: str) -> tuple[float, float]:
    """(peak RSS, growth) in MiB of a fresh process doing ``what`` (VmHWM: exec resets it)."""
    code = (
        "import sys; sys.path.insert(0, 'bench');"
        "from clearance import make_plan; from ocu.safety.clearance import Clearance;"
        "import re;"
        "from ocu.safety.search import all_pairs_near;"
        f"plan = make_plan({k}, {n}); _ = plan.legs;"
        "base = int(re.search(r'VmRSS:\\s+(\\d+)', open('/proc/self/status').read())[1]);"
        f"{what};"
        "hwm = int(re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read())[1]);"
        "print(base, hwm)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    base, hwm = (int(x) / 1024.0 for x in out.stdout.split())
    return hwm, hwm - base


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--k", type=int, default=1000)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--edits", type=int, default=200)
    ap.add_argument("--skip-naive", action="store_true")
    args = ap.parse_args()
    plan = make_plan(args.k, args.n)
    _ = plan.legs
    legs = plan.legs
    circ = legs.indices(legs.circulation)
    pairs = circ.size * (circ.size - 1) // 2
    cert = Clearance.build(plan)
    full_s = median_s(lambda: Clearance.build(make_plan(args.k, args.n)).report(), args.repeat)
    kernel = cert.kernel
    general_s = median_s(lambda: all_pairs_near(kernel, circ, circ), max(3, args.repeat // 2))
    general = all_pairs_near(kernel, circ, circ)
    agree = abs(float(general.d.min()) - cert.class_min(PairClass.CIRCULATION))
    naive_s = naive_min = float("nan")
    if not args.skip_naive:
        t0 = time.perf_counter()
        naive_min = naive_all_pairs(plan)
        naive_s = time.perf_counter() - t0
    # edit check: move vertices by a few metres, one at a time, from the base certificate
    rng = np.random.default_rng(7)
    lat_lon = plan.vertex_latlon(0)
    edit_times = []
    for _ in range(args.edits):
        j = int(rng.integers(plan.cells[0].n))
        lat, lon = lat_lon[j] + rng.normal(scale=2e-5, size=2)
        verdict = check_move(cert, cell=0, vertex=j, lat=float(lat), lon=float(lon))
        edit_times.append(verdict.elapsed_s)
    peak = peak_memory(args.k, args.n, "Clearance.build(plan).report()")
    peak_general = peak_memory(
        args.k,
        args.n,
        "kern = Clearance.build(plan).kernel; c = plan.legs.indices(plan.legs.circulation);"
        "all_pairs_near(kern, c, c)",
    )
    result = {
        "k": args.k,
        "n": args.n,
        "legs": len(legs),
        "circulation_pairs": pairs,
        "full_certificate_median_s": full_s,
        "general_all_pairs_median_s": general_s,
        "naive_all_pairs_s": naive_s,
        "min_circulation_m": cert.class_min(PairClass.CIRCULATION),
        "general_minus_symmetric_m": agree,
        "naive_minus_symmetric_m": abs(naive_min - cert.class_min(PairClass.CIRCULATION)),
        "edit_check_median_ms": 1e3 * statistics.median(edit_times),
        "edit_check_p90_ms": 1e3 * float(np.percentile(edit_times, 90)),
        "full_certificate_peak_rss_mib": peak[0],
        "full_certificate_rss_growth_mib": peak[1],
        "general_all_pairs_peak_rss_mib": peak_general[0],
        "general_all_pairs_rss_growth_mib": peak_general[1],
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
