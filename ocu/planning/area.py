"""The area of interest and the circle the circulant is placed on.

Either a centre + radius, or a GeoJSON polygon: then the circle is the largest one inscribed in
it (shapely's maximum inscribed circle), shrunk by a configurable inset.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon, shape

from ocu.config import AreaConfig
from ocu.errors import PlanError
from ocu.planning.geodesy import FloatArray, LocalFrame


@dataclass(frozen=True, slots=True)
class Circle:
    """A circle in the local ENU plane (metres)."""

    center: tuple[float, float]
    radius: float


@dataclass(frozen=True, slots=True)
class Area:
    """The area of interest in ENU metres and the circle placed on it."""

    boundary: FloatArray  #: (m, 2) closed ring of the area (a polygon of the circle if none)
    circle: Circle
    holes: tuple[FloatArray, ...] = ()  #: (m, 2) closed rings the area leaves out

    @property
    def polygon(self) -> Polygon:
        """The area as one shapely polygon, its holes left out."""
        return Polygon(self.boundary, list(self.holes)).buffer(0)


def _load_geojson(source: Path | dict[str, Any]) -> dict[str, Any]:
    if isinstance(source, dict):
        return source
    try:
        data: dict[str, Any] = json.loads(Path(source).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PlanError(f"area polygon file {source} does not exist") from None
    except json.JSONDecodeError as exc:
        raise PlanError(f"area polygon file {source} is not JSON: {exc}") from None
    return data


def _polygon_geometry(data: dict[str, Any]) -> dict[str, Any]:
    kind = data.get("type")
    if kind == "FeatureCollection":
        feats = data.get("features") or []
        if len(feats) != 1:
            raise PlanError("the area GeoJSON FeatureCollection must hold exactly one polygon")
        return _polygon_geometry(feats[0])
    if kind == "Feature":
        geom = data.get("geometry")
        if not isinstance(geom, dict):
            raise PlanError("the area GeoJSON Feature has no geometry")
        return geom
    if kind == "Polygon":
        return data
    raise PlanError(f"the area GeoJSON must be a Polygon (got {kind!r})")


def _lonlat_polygon(source: Path | dict[str, Any]) -> Polygon:
    """The area's GeoJSON polygon in lon/lat degrees, checked."""
    geom = _polygon_geometry(_load_geojson(source))
    try:
        poly_ll = shape(geom)
    except (ValueError, TypeError, AttributeError, IndexError) as exc:
        raise PlanError(f"the area polygon is malformed: {exc}") from None
    if not isinstance(poly_ll, Polygon) or poly_ll.is_empty:
        raise PlanError("the area GeoJSON must be a non-empty Polygon")
    ring = np.asarray(poly_ll.exterior.coords, dtype=float)
    if not np.all(np.isfinite(ring)):
        raise PlanError("the area polygon has non-finite coordinates")
    if np.any(np.abs(ring[:, 1]) > 90) or np.any(np.abs(ring[:, 0]) > 180):
        raise PlanError("the area polygon has coordinates out of range (GeoJSON is [lon, lat])")
    return poly_ll


def polygon_ring(source: Path | dict[str, Any]) -> FloatArray:
    """(m, 2) lon, lat degrees of the area polygon's outer ring, checked."""
    return np.asarray(_lonlat_polygon(source).exterior.coords, dtype=float)


def polygon_area(source: Path | dict[str, Any], frame: LocalFrame, *, inset_m: float) -> Area:
    """Largest inscribed circle of a GeoJSON polygon (lon/lat degrees), minus ``inset_m``."""
    poly_ll = _lonlat_polygon(source)
    ring = np.asarray(poly_ll.exterior.coords, dtype=float)
    enu = frame.to_enu(ring[:, 1], ring[:, 0])[:, :2]
    holes = [
        frame.to_enu(np.asarray(h.coords)[:, 1], np.asarray(h.coords)[:, 0])[:, :2]
        for h in poly_ll.interiors
    ]
    poly = Polygon(enu, holes)
    if not poly.is_valid:
        raise PlanError(
            f"the area polygon is not valid ({shapely.is_valid_reason(poly)}); "
            "fix its ring (no self-intersections, at least 3 distinct corners)"
        )
    tolerance = max(1e-3, 1e-6 * float(np.sqrt(poly.area)))
    line = shapely.maximum_inscribed_circle(poly, tolerance)
    cx, cy = line.coords[0]
    radius = float(line.length) - inset_m
    if radius <= 0:
        raise PlanError(
            f"the inset {inset_m} m leaves no room: the largest circle in the area has radius "
            f"{line.length:.1f} m"
        )
    return Area(boundary=enu, circle=Circle((float(cx), float(cy)), radius), holes=tuple(holes))


def circle_area(center_enu: tuple[float, float], radius: float) -> Area:
    """An area that is just the given circle."""
    theta = np.linspace(0.0, 2 * np.pi, 129)
    ring = np.stack(
        [center_enu[0] + radius * np.cos(theta), center_enu[1] + radius * np.sin(theta)], axis=-1
    )
    return Area(boundary=ring, circle=Circle(center_enu, radius))


def resolve_area(cfg: AreaConfig, frame: LocalFrame) -> Area:
    """The :class:`Area` of a configuration, in ``frame``."""
    if cfg.polygon_geojson is not None:
        return polygon_area(cfg.polygon_geojson, frame, inset_m=cfg.inset_m)
    assert cfg.center is not None and cfg.radius_m is not None  # guaranteed by AreaConfig
    c = frame.to_enu(cfg.center.lat, cfg.center.lon)
    radius = cfg.radius_m - cfg.inset_m
    if radius <= 0:
        raise PlanError(f"inset_m = {cfg.inset_m} leaves no circle of radius {cfg.radius_m} m")
    return circle_area((float(c[0]), float(c[1])), radius)
