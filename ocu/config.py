"""Mission configuration: one validated TOML file (pydantic models).

The same fields can be given as CLI flags; :func:`load_mission` merges a file with overrides.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ocu.errors import ConfigError

#: the most drones one plan holds: its certificate is checked in about a second (k = 1000,
#: n = 2000 on one core), and one circulant cell of more has sub-millimetre clearance anyway
K_MAX = 1000
#: the most vertices: a table of 2n + k + 1 waypoints each drone holds, checked as quickly
N_MAX = 2000
#: the farthest the plan's local frame (a tangent plane at the site) is used for
REACH_MAX_M = 20_000.0
#: the most drones a plan of many cells holds (its certificate grows near-linearly: 5 s here)
DRONES_MAX = 10_000


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class LatLon(_Model):
    """A geodetic position in degrees (WGS-84)."""

    lat: float = Field(ge=-90.0, le=90.0)
    lon: float = Field(ge=-180.0, le=180.0)

    @classmethod
    def parse(cls, text: str) -> LatLon:
        """Parse ``"LAT,LON"`` (degrees)."""
        parts = text.split(",")
        if len(parts) != 2:
            raise ConfigError(f"{text!r} is not LAT,LON (example: 40.2,-74.05)")
        try:
            lat, lon = (float(p) for p in parts)
        except ValueError:
            raise ConfigError(
                f"{text!r} is not LAT,LON with numbers (example: 40.2,-74.05)"
            ) from None
        try:
            return cls(lat=lat, lon=lon)
        except ValidationError as exc:
            raise ConfigError(f"{text!r}: {_first_error(exc)}") from None


class AreaConfig(_Model):
    """Area of interest: a centre + radius, or a GeoJSON polygon (largest inscribed circle)."""

    center: LatLon | None = None
    radius_m: float | None = Field(
        default=None,
        gt=0.0,
        json_schema_extra={"maximum": REACH_MAX_M},
        description=f"metres; at most {REACH_MAX_M:g} (the site's local frame holds that far)",
    )
    polygon_geojson: Path | dict[str, Any] | None = None
    inset_m: float = Field(default=0.0, ge=0.0, le=REACH_MAX_M)

    @model_validator(mode="after")
    def _one_shape(self) -> Self:
        if self.radius_m is not None and self.radius_m > REACH_MAX_M:
            raise ValueError(
                f"radius_m = {self.radius_m:g} is more than {REACH_MAX_M:g} m: no drone flies "
                "that far, and the plan's local frame (a plane at the site) holds only that far"
            )
        circle = self.center is not None or self.radius_m is not None
        if circle and self.polygon_geojson is not None:
            raise ValueError("give either center + radius_m or polygon_geojson, not both")
        if self.polygon_geojson is None and (self.center is None or self.radius_m is None):
            raise ValueError("the area needs center and radius_m (or a polygon_geojson)")
        return self


class PadConfig(_Model):
    """Launch/landing pads (Section VI-B).

    ``radial`` (space division): pad i stands ``offset_m`` radially outside vertex i, so launch
    and landing legs stay clear of the other drones' legs. ``site``: pads clustered at the
    maintenance site ``spacing_m`` apart; their legs converge, so the launch schedule keeps
    conflicting ones apart in time (time division).
    """

    layout: Literal["radial", "site"] = "radial"
    offset_m: float = Field(default=20.0, gt=0.0, le=2000.0)
    spacing_m: float = Field(default=6.0, gt=0.0, le=500.0)
    altitude_m: float = Field(default=0.0, ge=-500.0, le=1000.0)


class CellsConfig(_Model):
    """Many cells: the swarm tiled over the area as independent circulant cells (issue 15).

    One cell clears its legs by less than (H - L) / (k - 1), so a large swarm flies as many
    small cells of ``k`` drones and ``n`` vertices each (the mission's ``k`` and ``n`` are then
    per cell), on circles of ``radius_m`` set out on a hexagonal lattice over the area, spread
    as far apart as the area allows and never closer than their pads and the separation need.
    """

    drones: int = Field(
        ge=3, le=DRONES_MAX, description="drones in all (a multiple of k, the drones per cell)"
    )
    radius_m: float = Field(gt=0.0, le=2000.0, description="each cell's circle (m)")
    coverage_m: float = Field(
        default=100.0, gt=0.0, le=5000.0,
        description="the coverage figure: the share of the area within this of a vertex",
    )  # fmt: skip


class AirframeConfig(_Model):
    """The airframes' energy and turnaround: what the recharge rotation and its advisor
    (``ocu plan --advise``) plan with. In flight the onboard energy rule decides from what
    each battery really used; these figures only forecast."""

    battery_wh: float = Field(
        default=80.0, gt=0.0, le=100_000.0, description="battery energy of one airframe (Wh)"
    )
    power_w: float = Field(
        default=220.0, gt=0.0, le=100_000.0,
        description="electric power one airframe draws flying level at the plan's speed (W)",
    )  # fmt: skip
    climb_power_w: float = Field(
        default=300.0, gt=0.0, le=100_000.0,
        description="electric power one airframe draws climbing at the plan's climb speed (W)",
    )  # fmt: skip
    charge_s: float = Field(
        default=0.0, ge=0.0, le=7 * 86_400.0,
        description="time on a charger from empty to full (s); a battery swap: its minutes; "
        "0: ready again at once",
    )  # fmt: skip
    spares: int = Field(
        default=0, ge=0, le=10_000,
        description="spare airframes at the maintenance site (besides one per drone): the "
        "advisor's starting count",
    )  # fmt: skip


class MissionConfig(_Model):
    """Everything a plan is built from. Altitudes are metres relative to home (the site)."""

    k: int = Field(
        ge=3,
        json_schema_extra={"maximum": K_MAX},
        description="number of drones (swarm IDs 0..k-1)",
    )
    n: int = Field(
        json_schema_extra={"maximum": N_MAX},
        description="vertices of G_n(1, k-1); a multiple of k greater than k",
    )
    site: LatLon = Field(description="maintenance site: home of every drone")
    area: AreaConfig
    low_m: float = Field(le=1000.0, description="low altitude L of waypoints j^1")
    high_m: float = Field(le=1000.0, description="high altitude H of waypoints j^2")
    ceiling_m: float = Field(
        default=120.0, gt=0.0, le=1000.0, description="legal ceiling for the advisor"
    )
    bearing_deg: float = Field(
        default=0.0, ge=-360.0, le=360.0, description="compass bearing of vertex 0 from centre"
    )
    separation_m: float = Field(
        default=5.0, gt=0.0, le=1000.0, description="minimum drone separation"
    )
    corridor_m: float = Field(
        default=2.0, ge=0.0, le=500.0, description="GPS + tracking allowance per drone"
    )
    reach_m: float = Field(
        default=5000.0, gt=0.0, le=REACH_MAX_M,
        description="the farthest from the maintenance site a drone may fly: the far edge of "
        "the area must be within it",
    )  # fmt: skip
    cruise_speed_mps: float = Field(default=8.0, gt=0.0, le=40.0)
    climb_speed_mps: float = Field(default=2.5, gt=0.0, le=20.0)
    descent_speed_mps: float = Field(default=1.5, gt=0.0, le=20.0)
    accel_mps2: float = Field(
        default=2.5, ge=0.5, le=5.0,
        description="acceleration along a leg (ArduCopter WPNAV_ACCEL / 100): every leg "
        "starts and ends at rest, so the plan's leg times include speeding up and braking",
    )  # fmt: skip
    jerk_mps3: float = Field(
        default=1.0, ge=1.0, le=20.0,
        description="jerk along a leg (ArduCopter WPNAV_JERK): with accel_mps2, how long a "
        "leg takes to reach its speed and to brake",
    )  # fmt: skip
    wind_limit_mps: float = Field(
        default=8.0, ge=0.0, le=50.0,
        description="strongest steady wind the mission flies in: the corridor must have been "
        "measured up to it (ocu envelope), and above it the OCU acts (wind_action)",
    )  # fmt: skip
    wind_action: Literal["alarm", "hold", "return"] = Field(
        default="hold",
        description="when an autopilot estimates more wind than wind_limit_mps: alarm only, "
        "also hold launches (default), or also bring the flying drones home",
    )
    preflight: Literal["correct", "refuse"] = Field(
        default="correct",
        description="an airframe whose failsafe parameters fail the safe profile (ocu.preflight)"
        ": set them, with read-back (default), or refuse its launch with the differences",
    )
    pads: PadConfig = PadConfig()
    airframe: AirframeConfig = AirframeConfig()
    cells: CellsConfig | None = Field(
        default=None, description="tile the area with many cells of k drones (k, n per cell)"
    )

    @property
    def drones(self) -> int:
        """Drones in all: ``k``, or ``cells.drones`` for a plan of many cells."""
        return self.k if self.cells is None else self.cells.drones

    @model_validator(mode="after")
    def _method_constraints(self) -> Self:
        if self.k > K_MAX:
            raise ValueError(
                f"k = {self.k} is more than {K_MAX}, the most drones one plan holds (its "
                "certificate must be checked in about a second, and one cell of more drones "
                "clears its legs by less than a millimetre)"
            )
        if self.n > N_MAX:
            raise ValueError(
                f"n = {self.n} is more than {N_MAX}, the most vertices one plan holds (every "
                "drone carries a table of 2n + k + 1 waypoints, and the certificate checks them "
                "all)"
            )
        if self.n <= self.k:
            raise ValueError(
                f"n = {self.n} must be greater than k = {self.k} (try n = {2 * self.k})"
            )
        if self.n % self.k:
            lo = (self.n // self.k) * self.k
            hint = f"{lo} or {lo + self.k}" if lo > self.k else f"{lo + self.k}"
            raise ValueError(f"k = {self.k} must divide n = {self.n} (try n = {hint})")
        if not self.low_m < self.high_m:
            raise ValueError(f"low_m = {self.low_m} must be below high_m = {self.high_m}")
        if self.low_m <= 0:
            raise ValueError(f"low_m = {self.low_m} must be above the ground (> 0 m)")
        if self.pads.altitude_m > self.low_m:
            raise ValueError(
                f"pads.altitude_m (Z) = {self.pads.altitude_m} must not exceed low_m = {self.low_m}"
            )
        if self.high_m > self.ceiling_m:
            raise ValueError(f"high_m = {self.high_m} is above ceiling_m = {self.ceiling_m}")
        if self.cells is not None:
            total = self.cells.drones
            if total % self.k:
                lo, hi = total // self.k * self.k, (total // self.k + 1) * self.k
                hint = f"{lo} or {hi}" if lo >= self.k else f"{hi}"
                raise ValueError(
                    f"cells.drones = {total} is not a multiple of k = {self.k}, the drones per "
                    f"cell (try cells.drones = {hint})"
                )
            if self.pads.layout != "radial":
                raise ValueError(
                    "a plan of many cells needs pads.layout = 'radial' (pads beside each cell;"
                    " one shared site would route every launch across other cells' legs)"
                )
        return self

    @property
    def requirement_m(self) -> float:
        """Minimum leg-to-leg distance a plan must keep: separation + 2 x corridor."""
        return self.separation_m + 2.0 * self.corridor_m


def _first_error(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(parts)


def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = data
    for depth, key in enumerate(keys[:-1]):
        node = node.setdefault(key, {})
        if not isinstance(node, dict):
            where = ".".join(keys[: depth + 1])
            raise ConfigError(f"{where} must be a table (e.g. [mission.{where}]), not {node!r}")
    node[keys[-1]] = value


#: an area is one shape: setting a key of one drops the other shape's keys from the file
_AREA_SHAPES = {"center": "circle", "radius_m": "circle", "polygon_geojson": "polygon"}


def load_mission(
    path: Path | None = None, overrides: dict[str, Any] | None = None
) -> MissionConfig:
    """Load a mission file (TOML) and apply dotted-key overrides (e.g. ``{"area.radius_m": 300}``).

    Raises :class:`ConfigError` with every problem named by its field.
    """
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"mission file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"mission file {path} is not valid TOML: {exc}") from None
        data = data.get("mission", data)
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: 'mission' must be a table ([mission]), not {data!r}")
        area = data.get("area", {})
        if not isinstance(area, dict):
            raise ConfigError(f"{path}: 'area' must be a table ([mission.area]), not {area!r}")
        poly = area.get("polygon_geojson")
        if isinstance(poly, str):
            area["polygon_geojson"] = str((path.parent / poly).resolve())
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    shapes = {
        _AREA_SHAPES[k.removeprefix("area.")]
        for k in given
        if k.removeprefix("area.") in _AREA_SHAPES and k.startswith("area.")
    }
    if len(shapes) == 1 and isinstance(data.get("area"), dict):
        keep = shapes.pop()
        data["area"] = {k: v for k, v in data["area"].items() if _AREA_SHAPES.get(k, keep) == keep}
    for key, value in given.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{key} = {value} is not a finite number")
        _set_path(data, key, value)
    try:
        return MissionConfig.model_validate(data)
    except ValidationError as exc:
        where = f" in {path}" if path else ""
        raise ConfigError(f"invalid mission{where}: {_first_error(exc)}") from None
