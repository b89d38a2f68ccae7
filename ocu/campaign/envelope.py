"""A campaign's cross-track figures as a corridor envelope (the file ``ocu envelope`` writes).

Each measured run flew its airframes in steady winds drawn up to the run's ``wind``; its row is
at that speed, so :meth:`~ocu.safety.envelope.Envelope.required_corridor` up to a wind limit
counts every run whose winds stayed within the limit. Runs at the same speed share a row (the
largest p99, p99.9 and maximum; the fraction outside weighted by the seconds tracked). The
gusts and GPS error stated are the largest any run had. ``ocu plan --envelope`` and ``[service]
envelope`` then hold the mission's ``corridor_m`` to what the campaign measured.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ocu.cli.soak import GPS_NOISE_M, GUST_MPS, WIND_MPS
from ocu.safety.envelope import Envelope, WindRow


def campaign_envelope(report: dict[str, Any]) -> Envelope | None:
    """None when no run tracked a planned leg."""
    rows: dict[float, list[dict[str, Any]]] = {}
    gust = gps = 0.0
    for r in report["runs_detail"]:
        if r["status"] != "measured" or not r.get("seconds_tracked"):
            continue
        cond = r["conditions"]
        rows.setdefault(float(cond.get("wind", WIND_MPS)), []).append(r)
        gust = max(gust, float(cond.get("gust", GUST_MPS)))
        gps = max(gps, float(cond.get("gps_noise", GPS_NOISE_M)[1]))
    if not rows:
        return None
    winds = []
    for wind, runs in sorted(rows.items()):
        tracked = sum(float(r["seconds_tracked"]) for r in runs)
        outside = sum(float(r["fraction_outside_corridor"]) * r["seconds_tracked"] for r in runs)
        winds.append(WindRow(
            wind_mps=wind, p99_m=max(r["p99_cross_track_m"] for r in runs),
            p999_m=max(r["p999_cross_track_m"] for r in runs),
            max_m=max(r["max_cross_track_m"] for r in runs),
            fraction_outside=min(1.0, outside / tracked), seconds_tracked=round(tracked, 1),
        ))  # fmt: skip
    c = report["campaign"]
    return Envelope(
        autopilot=(
            "sitl stand-in (ArduCopter-like position controller), firmware_rules agent: "
            f"campaign of {c['runs']} soaks with faults ({c['file']}, seed {c['seed']}); a row's "
            "runs flew steady winds up to its speed"
        ),
        mission=c["mission"], gust_mps=gust, gps_noise_m=gps,
        corridor_flown_m=float(report["certificate"]["corridor_m"]), winds=tuple(winds),
    )  # fmt: skip


def write_envelope(env: Envelope, path: Path) -> Path:
    path.write_text(json.dumps(env.model_dump(mode="json"), indent=1) + "\n", encoding="utf-8")
    return path
