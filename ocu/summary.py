"""A plan with its certificate and schedule, as one JSON-ready object (CLI ``--json``, REST)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ocu.planning.plan import Plan
from ocu.planning.schedule import Schedule, launch_schedule
from ocu.planning.tiling import coverage_share
from ocu.safety.clearance import Clearance, ClearanceReport, ClosestPair


@dataclass(frozen=True)
class PlannedMission:
    """Everything the operator is shown about a plan."""

    plan: Plan
    clearance: Clearance
    report: ClearanceReport
    schedule: Schedule

    @classmethod
    def of(cls, plan: Plan, clearance: Clearance | None = None) -> PlannedMission:
        cert = clearance if clearance is not None else Clearance.build(plan)
        report = cert.report()
        return cls(
            plan=plan,
            clearance=cert,
            report=report,
            schedule=launch_schedule(plan, cert.access_conflicts()),
        )


def _pair(c: ClosestPair | None) -> dict[str, Any] | None:
    if c is None:
        return None
    return {
        "distance_m": c.distance_m,
        "class": c.pair_class.value,
        "legs": [c.leg_a_text, c.leg_b_text],
        "where": {"lat": c.where[0], "lon": c.where[1], "alt_m": c.where[2]},
        "point_a_enu_m": list(c.point_a),
        "point_b_enu_m": list(c.point_b),
    }


def _num(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def clearance_json(r: ClearanceReport) -> dict[str, Any]:
    return {
        "min_m": _num(r.min_m),
        "circulation_min_m": _num(r.circulation_min_m),
        "access_min_m": _num(r.access_min_m),
        "pads_min_m": _num(r.pads_min_m),
        "requirement_m": r.requirement_m,
        "separation_m": r.separation_m,
        "corridor_m": r.corridor_m,
        "pads_time_divided": r.pads_time_divided,
        "ok": r.ok,
        "method": r.method,
        "closest": _pair(r.closest),
        "worst_pairs": [_pair(p) for p in r.worst_pairs],
        "verdict": r.verdict(),
    }


def tiling_json(p: Plan) -> dict[str, Any] | None:
    """A plan of many cells: the lattice and the coverage (None for one cell)."""
    t, cells = p.tiling, p.config.cells
    if t is None or cells is None:
        return None
    vertices = np.concatenate([c.xy for c in p.cells])
    return {
        "cells": len(p.cells),
        "drones_per_cell": p.cells[0].k,
        "pitch_m": t.pitch_m,
        "gap_m": t.gap_m,
        "densest_pitch_m": t.min_pitch_m,
        "capacity": t.capacity,
        "footprint_m": t.footprint_m,
        "coverage": {
            "distance_m": cells.coverage_m,
            "share": coverage_share(p.area.boundary, vertices, cells.coverage_m, p.area.holes),
        },
    }


def mission_json(m: PlannedMission) -> dict[str, Any]:
    p, s = m.plan, m.schedule
    cells = []
    for c in p.cells:
        ll = p.vertex_latlon(c.index)
        center = p.frame.to_geodetic(np.array([c.center[0], c.center[1], 0.0]))
        cells.append(
            {
                "index": c.index,
                "k": c.k,
                "n": c.n,
                "first_drone": c.first_drone,
                "radius_m": c.radius,
                "low_m": c.low,
                "high_m": c.high,
                "center": {"lat": float(center[0]), "lon": float(center[1])},
                "vertices": [
                    {"vertex": j, "lat": float(ll[j, 0]), "lon": float(ll[j, 1])}
                    for j in range(c.n)
                ],
            }
        )
    first = p.cells[0]
    return {
        "k": p.drones,
        "n": sum(c.n for c in p.cells),
        "radius_m": first.radius,
        "cells": cells,
        "round": {
            "length_m": float(s.round_m.max()),
            "time_s": float(s.round_s.max()),
            "cruise_speed_mps": p.config.cruise_speed_mps,
        },
        "revisit": {
            "per_vertex_s": [float(x) for x in s.revisit_s],
            "worst_s": s.worst_revisit_s,
            "synchronized_worst_s": float(s.synchronized_revisit_s.max()),
            "drifting": s.drifting,
        },
        "schedule": [
            {
                "drone": x.drone,
                "launch_s": x.launch_s,
                "access_s": x.access_s,
                "cycle_start_s": x.cycle_start_s,
            }
            for x in s.slots
        ],
        "pads": {
            "layout": p.config.pads.layout,
            "positions": [
                {"drone": g, "lat": float(ll[0]), "lon": float(ll[1]), "alt_m": float(ll[2])}
                for g, ll in enumerate(p.pads_geodetic())
            ],
        },
        "clearance": clearance_json(m.report),
        "tiling": tiling_json(p),
    }
