"""Vehicle and swarm configuration: defaults, config files (JSON or TOML), validation.

A config file is optional. Its shape (TOML shown; JSON uses the same keys)::

    home = [47.397742, 8.545594, 488.0]   # used when --home is not given
    spacing = 5.0                          # metres between default pads
    [defaults]                             # applies to every vehicle
    speed_h = 10.0
    [radio]                                # the link model (sitl._radio); default: loopback
    latency_ms = 20.0
    bytes_per_s = 7200.0                   # one 57.6 kbit/s radio for every vehicle
    [[vehicle]]                            # vehicle 0 (or give "index")
    home = [47.3978, 8.5456, 488.0]
    battery_wh = 60.0
    signing_key = "000102...1f"            # 64 hex digits, or any passphrase (SHA-256 of it)

Every key of :class:`VehicleConfig` except ``sysid`` may appear in ``defaults`` and in a
``vehicle`` entry; ``sysid`` only in a ``vehicle`` entry. Unknown keys are errors.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sitl._errors import ConfigError
from sitl._geo import offset_latlon

Home = tuple[float, float, float]


@dataclass(frozen=True, slots=True, kw_only=True)
class VehicleConfig:
    """Everything that can differ between two simulated airframes.

    Speeds in m/s, acceleration in m/s², energy in Wh, power in W, times in simulated seconds,
    wind direction in degrees the wind blows *from*, GPS noise as a 1-sigma error in metres.

    Start-up, in simulated seconds after each boot (defaults measured on ArduCopter 4.5.5
    SITL): a 3-D GPS fix after ``gps_fix_delay``; the EKF sets its origin and home after
    ``ekf_origin_delay`` (HOME_POSITION; arming in STABILIZE allowed) and uses GPS after
    ``ekf_delay`` ("EKF3 IMU0 is using GPS"; position modes may arm). Neither comes before the
    fix, and an ``ekf_delay`` below ``ekf_origin_delay`` brings the origin forward to it.
    """

    sysid: int
    home: Home
    speed_h: float = 10.0
    speed_up: float = 2.5
    speed_dn: float = 1.5
    accel: float = 2.5
    battery_wh: float = 80.0
    battery_cells: int = 4
    power_hover_w: float = 180.0
    power_cruise_w: float = 220.0
    power_climb_w: float = 300.0
    signing_key: bytes | None = field(default=None, repr=False)
    wind_speed: float = 0.0
    wind_dir: float = 0.0
    wind_gust: float = 0.0
    gps_noise_m: float = 0.0
    gps_fix_delay: float = 10.0
    ekf_origin_delay: float = 20.0
    ekf_delay: float = 41.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.sysid <= 254:
            raise ConfigError(f"sysid {self.sysid} outside 1..254")
        lat, lon, alt = self.home
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
            raise ConfigError(f"home {self.home} is not a valid lat, lon, alt")
        positive = ("speed_h", "speed_up", "speed_dn", "accel", "battery_wh", "power_hover_w")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}")
        for name in ("power_cruise_w", "power_climb_w", "wind_speed", "wind_gust"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be >= 0, got {value!r}")
        if not (math.isfinite(self.gps_noise_m) and self.gps_noise_m >= 0):
            raise ConfigError(f"gps_noise_m must be >= 0, got {self.gps_noise_m!r}")
        for name in ("gps_fix_delay", "ekf_origin_delay", "ekf_delay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be >= 0, got {value!r}")
        if not 1 <= self.battery_cells <= 14:
            raise ConfigError(f"battery_cells {self.battery_cells} outside 1..14")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ConfigError("signing_key must be 32 bytes")


_KEYS = {f.name for f in dataclasses.fields(VehicleConfig)}
_TOP_KEYS = {"home", "spacing", "defaults", "vehicle", "radio"}  # radio: sitl._radio


def signing_key_from_text(text: str) -> bytes:
    """64 hex digits are the key itself; anything else is a passphrase hashed with SHA-256.
    Twin of ``firmware_rules/_signing.py`` ``key_from_text`` (sitl imports none of our
    packages): change both together."""
    stripped = text.strip()
    if len(stripped) == 64:
        try:
            return bytes.fromhex(stripped)
        except ValueError:
            pass
    if not stripped:
        raise ConfigError("signing_key must not be empty")
    return hashlib.sha256(stripped.encode()).digest()


def parse_home(value: Any) -> Home:
    """``"lat,lon[,alt]"`` or a 2/3-sequence of numbers → ``(lat, lon, alt)``."""
    if isinstance(value, str):
        parts: Sequence[Any] = [p for p in value.split(",") if p.strip()]
    elif isinstance(value, Sequence):
        parts = value
    else:
        raise ConfigError(f"home must be 'LAT,LON[,ALT]' or a list, got {value!r}")
    if len(parts) not in (2, 3):
        raise ConfigError(f"home needs 2 or 3 numbers (lat, lon[, alt]), got {value!r}")
    try:
        nums = [float(p) for p in parts]
    except (TypeError, ValueError):
        raise ConfigError(f"home must be numbers, got {value!r}") from None
    if not all(math.isfinite(x) for x in nums):
        raise ConfigError(f"home must be finite numbers, got {value!r}")
    if not (-90.0 <= nums[0] <= 90.0 and -180.0 <= nums[1] <= 180.0):
        raise ConfigError(f"home {value!r} is outside latitude -90..90 / longitude -180..180")
    return (nums[0], nums[1], nums[2] if len(nums) == 3 else 0.0)


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a JSON (``.json``) or TOML (anything else) config file into a plain mapping."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror}") from None
    try:
        data = json.loads(raw) if p.suffix.lower() == ".json" else tomllib.loads(raw.decode())
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {p} is not valid: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {p} must hold a table/object at the top")
    return data


def default_pads(n: int, home: Home, spacing: float) -> list[Home]:
    """Pads on a square grid ``spacing`` metres apart, centred on ``home``."""
    cols = max(1, math.ceil(math.sqrt(n)))
    rows = math.ceil(n / cols)
    pads: list[Home] = []
    for i in range(n):
        r, c = divmod(i, cols)
        north = (r - (rows - 1) / 2.0) * spacing
        east = (c - (cols - 1) / 2.0) * spacing
        lat, lon = offset_latlon(home[0], home[1], north, east)
        pads.append((lat, lon, home[2]))
    return pads


def _coerce(name: str, value: Any) -> Any:
    if name == "home":
        return parse_home(value)
    if name == "signing_key":
        if value is None:
            return None
        if isinstance(value, bytes):
            return value
        if isinstance(value, str):
            return signing_key_from_text(value)
        raise ConfigError("signing_key must be a string")
    if name in ("sysid", "battery_cells", "seed"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    return float(value)


def startup_times(c: VehicleConfig) -> tuple[float, float, float]:
    """Seconds after boot of the GPS fix, the EKF origin (home) and the EKF using GPS."""
    fix = c.gps_fix_delay
    ready = max(fix, c.ekf_delay)
    return fix, min(max(fix, c.ekf_origin_delay), ready), ready


def _entry(where: str, raw: Any, allow_sysid: bool) -> dict[str, Any]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where} must be a table/object")
    allowed = _KEYS | ({"index"} if allow_sysid else set())
    if not allow_sysid:
        allowed = allowed - {"sysid"}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}")
    return {k: (v if k == "index" else _coerce(k, v)) for k, v in raw.items()}


def build_vehicle_configs(
    *,
    vehicles: int | None,
    home: Home | None,
    config: Mapping[str, Any] | None = None,
    seed: int = 0,
) -> list[VehicleConfig]:
    """Combine the CLI/API options with an optional config mapping into per-vehicle configs.

    ``vehicles`` defaults to the number of ``vehicle`` entries in the config; ``home`` to the
    config's top-level ``home``. Vehicle ``i`` gets sysid ``i % 254 + 1`` unless its entry says
    otherwise: MAVLink system ids are 8-bit, so beyond 254 vehicles they repeat (each vehicle
    still has its own ports; only the shared GCS port needs them distinct).
    """
    cfg = dict(config or {})
    unknown = sorted(set(cfg) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"config: unknown top-level key(s) {', '.join(unknown)}")
    defaults = _entry("config [defaults]", cfg.get("defaults", {}), allow_sysid=False)
    raw_entries = cfg.get("vehicle", [])
    if not isinstance(raw_entries, list):
        raise ConfigError("config 'vehicle' must be a list of tables/objects")
    entries: dict[int, dict[str, Any]] = {}
    for pos, raw in enumerate(raw_entries):
        entry = _entry(f"config vehicle entry {pos}", raw, allow_sysid=True)
        index = entry.pop("index", pos)
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise ConfigError(f"config vehicle entry {pos}: index must be an integer >= 0")
        if index in entries:
            raise ConfigError(f"config: two entries for vehicle index {index}")
        entries[index] = entry
    n = vehicles if vehicles is not None else (max(entries) + 1 if entries else None)
    if n is None:
        raise ConfigError("the number of vehicles is needed (--vehicles or config entries)")
    if not 1 <= n <= 5000:
        raise ConfigError(f"vehicles must be 1..5000, got {n}")
    if entries and max(entries) >= n:
        raise ConfigError(f"config describes vehicle index {max(entries)} but only {n} vehicles")
    if home is None and "home" in cfg:
        home = parse_home(cfg["home"])
    spacing = cfg.get("spacing", 5.0)
    if isinstance(spacing, bool) or not isinstance(spacing, int | float) or spacing < 0:
        raise ConfigError("config 'spacing' must be a number >= 0")
    pads: list[Home] | None = default_pads(n, home, float(spacing)) if home else None
    result: list[VehicleConfig] = []
    for i in range(n):
        values: dict[str, Any] = {"sysid": i % 254 + 1, "seed": seed * 100_003 + i + 1}
        values.update(defaults)
        values.update(entries.get(i, {}))
        if "home" not in values:
            if pads is None:
                raise ConfigError(f"vehicle {i} has no home: give --home or a config home")
            values["home"] = pads[i]
        try:
            result.append(VehicleConfig(**values))
        except TypeError as exc:  # pragma: no cover - keys are pre-checked
            raise ConfigError(str(exc)) from None
    return result
