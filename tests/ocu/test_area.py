"""Area of interest: centre + radius, or the largest circle inscribed in a GeoJSON polygon."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ocu.errors import PlanError
from ocu.planning.geodesy import LocalFrame
from tests.ocu.conftest import MakePlan


def _square(lat0: float, lon0: float, side_deg: float) -> dict[str, object]:
    ring = [
        [lon0, lat0],
        [lon0 + side_deg, lat0],
        [lon0 + side_deg, lat0 + side_deg],
        [lon0, lat0 + side_deg],
        [lon0, lat0],
    ]
    return {"type": "Polygon", "coordinates": [ring]}


def test_geodesy_round_trip() -> None:
    frame = LocalFrame(40.0, -74.0)
    enu = frame.to_enu(40.01, -73.99, 55.0)
    back = frame.to_geodetic(enu)
    assert back == pytest.approx([40.01, -73.99, 55.0], abs=1e-9)
    assert 850 < enu[0] < 860 and 1100 < enu[1] < 1115  # ~0.01 deg at 40 N


def test_inscribed_circle_of_a_square(make_plan: MakePlan, tmp_path: Path) -> None:
    path = tmp_path / "area.geojson"
    path.write_text(
        json.dumps({"type": "Feature", "properties": {}, "geometry": _square(40.01, -74.0, 0.01)})
    )
    plan = make_plan(
        **{
            "area.center": None,
            "area.radius_m": None,
            "area.polygon_geojson": str(path),
            "area.inset_m": 25.0,
        }
    )
    c = plan.cells[0]
    frame = plan.frame
    corner = frame.to_enu(40.01, -74.0)
    far = frame.to_enu(40.02, -73.99)
    half = min(far[0] - corner[0], far[1] - corner[1]) / 2
    assert c.radius == pytest.approx(half - 25.0, rel=2e-3)
    centre = (corner[:2] + far[:2]) / 2
    assert np.hypot(*(np.asarray(c.center) - centre)) < 0.01 * half + abs(
        (far[0] - corner[0]) - (far[1] - corner[1])
    )
    # every vertex lies inside the polygon
    assert np.all(c.xy[:, 0] > corner[0]) and np.all(c.xy[:, 1] < far[1])


def test_invalid_polygon_is_refused_with_reason(make_plan: MakePlan) -> None:
    bowtie = {
        "type": "Polygon",
        "coordinates": [
            [[-74.0, 40.0], [-73.99, 40.01], [-73.99, 40.0], [-74.0, 40.01], [-74.0, 40.0]]
        ],
    }
    with pytest.raises(PlanError, match=r"not valid.*Self-intersection"):
        make_plan(**{"area.center": None, "area.radius_m": None, "area.polygon_geojson": bowtie})


def test_inset_larger_than_the_area_is_refused(make_plan: MakePlan) -> None:
    with pytest.raises(PlanError, match="inset"):
        make_plan(**{"area.radius_m": 100.0, "area.inset_m": 150.0})
