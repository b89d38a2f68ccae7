"""GeoJSON of a plan: vertices, each drone's legs, pads, the site, the area and the tightest pair.

Coordinates are [lon, lat, alt] with alt in metres relative to home (RFC 7946 order).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from firmware_rules import high_owner, low_owner
from ocu.planning.leg import LegKind
from ocu.planning.plan import Plan
from ocu.safety.clearance import ClearanceReport


def _pt(ll: Any) -> list[float]:
    return [round(float(ll[1]), 9), round(float(ll[0]), 9), round(float(ll[2]), 3)]


def plan_geojson(plan: Plan, report: ClearanceReport) -> dict[str, Any]:
    feats: list[dict[str, Any]] = []
    frame = plan.frame
    ring = frame.to_geodetic(
        np.column_stack([plan.area.boundary, np.zeros(len(plan.area.boundary))])
    )
    holes = [
        frame.to_geodetic(np.column_stack([h, np.zeros(len(h))])) for h in plan.area.holes
    ]  # the area's rings: its outline, then what it leaves out
    rings = [[_pt(p)[:2] for p in r] for r in [ring, *holes]]
    feats.append(
        {
            "type": "Feature",
            "properties": {"role": "area"},
            "geometry": {"type": "Polygon", "coordinates": rings},
        }
    )
    site = plan.config.site
    feats.append(
        {
            "type": "Feature",
            "properties": {"role": "maintenance_site"},
            "geometry": {"type": "Point", "coordinates": [site.lon, site.lat, 0.0]},
        }
    )
    for c in plan.cells:
        ll = frame.to_geodetic(np.column_stack([c.xy, np.zeros(c.n)]))
        for j in range(c.n):
            feats.append(
                {
                    "type": "Feature",
                    "properties": {
                        "role": "vertex",
                        "cell": c.index,
                        "vertex": j,
                        "low_m": c.low,
                        "high_m": c.high,
                        "low_drone": c.first_drone + low_owner(j, k=c.k),
                        "high_drone": c.first_drone + high_owner(j, k=c.k),
                    },
                    "geometry": {"type": "Point", "coordinates": _pt(ll[j])[:2]},
                }
            )
    legs = plan.legs
    p0 = frame.to_geodetic(legs.p0)
    p1 = frame.to_geodetic(legs.p1)
    for i in range(len(legs)):
        feats.append(
            {
                "type": "Feature",
                "properties": {
                    "role": "leg",
                    "kind": LegKind(int(legs.kind[i])).name.lower(),
                    "drone": int(legs.owner[i]),
                    "cell": int(legs.cell[i]),
                    "label": legs.label(i),
                },
                "geometry": {"type": "LineString", "coordinates": [_pt(p0[i]), _pt(p1[i])]},
            }
        )
    pads = plan.pads_geodetic()
    for g in range(plan.drones):
        feats.append(
            {
                "type": "Feature",
                "properties": {"role": "pad", "drone": g},
                "geometry": {"type": "Point", "coordinates": _pt(pads[g])},
            }
        )
    if report.closest is not None:
        pair = report.closest
        a = frame.to_geodetic(np.asarray(pair.point_a))
        b = frame.to_geodetic(np.asarray(pair.point_b))
        feats.append(
            {
                "type": "Feature",
                "properties": {
                    "role": "min_clearance",
                    "distance_m": pair.distance_m,
                    "legs": [pair.leg_a_text, pair.leg_b_text],
                    "ok": report.ok,
                },
                "geometry": {"type": "LineString", "coordinates": [_pt(a), _pt(b)]},
            }
        )
    return {"type": "FeatureCollection", "features": feats}
