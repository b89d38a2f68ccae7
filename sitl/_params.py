"""The vehicle's parameters (ArduCopter names, units and types) and the PARAM protocol.

Values travel as float32 with the ArduPilot "C cast" encoding (an INT16 parameter of 1500 is
sent as 1500.0). Some parameters drive the simulation (speeds, acceleration, wind); setting
them takes effect at once. Read-only ones (``SYSID_THISMAV``, ``SIM_SPEEDUP``) echo their value.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

_INT_RANGE = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2**31), 2**31 - 1)}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    type: int
    lo: float = -math.inf
    hi: float = math.inf
    read_only: bool = False


def default_specs() -> list[ParamSpec]:
    """The parameter table (defaults get overwritten per vehicle from its config)."""
    return [
        ParamSpec("SYSID_THISMAV", 1, INT16, 1, 255, read_only=True),
        ParamSpec("SYSID_MYGCS", 255, INT16, 1, 255),
        ParamSpec("FRAME_CLASS", 1, INT8, 0, 20),
        ParamSpec("FRAME_TYPE", 1, INT8, 0, 20),
        ParamSpec("ARMING_CHECK", 1, INT32),
        ParamSpec("DISARM_DELAY", 10, INT8, 0, 127),
        ParamSpec("WPNAV_SPEED", 1000, REAL32, 20, 3500),
        ParamSpec("WPNAV_SPEED_UP", 250, REAL32, 10, 1000),
        ParamSpec("WPNAV_SPEED_DN", 150, REAL32, 10, 500),
        ParamSpec("WPNAV_ACCEL", 250, REAL32, 50, 500),
        ParamSpec("WPNAV_RADIUS", 200, REAL32, 5, 1000),
        ParamSpec("WPNAV_ACCEL_Z", 100, REAL32, 20, 500),
        ParamSpec("WPNAV_JERK", 1, REAL32, 1, 20),
        ParamSpec("ANGLE_MAX", 3000, INT16, 1000, 8000),
        ParamSpec("RTL_ALT", 1500, INT32, 200, 300000),
        ParamSpec("RTL_ALT_FINAL", 0, INT32, 0, 1000),
        ParamSpec("RTL_SPEED", 0, INT16, 0, 2000),
        ParamSpec("LAND_SPEED", 50, INT16, 30, 200),
        ParamSpec("LAND_SPEED_HIGH", 0, INT16, 0, 500),
        ParamSpec("GUID_OPTIONS", 0, INT32),
        ParamSpec("GUID_TIMEOUT", 3, REAL32, 0.1, 5),
        ParamSpec("AUTO_OPTIONS", 0, INT32),
        ParamSpec("FENCE_ENABLE", 0, INT8, 0, 1),
        ParamSpec("GPS_TYPE", 1, INT8, 0, 30),
        ParamSpec("EK3_DRAG_BCOEF_X", 0, REAL32, 0, 1000),
        ParamSpec("EK3_DRAG_BCOEF_Y", 0, REAL32, 0, 1000),
        ParamSpec("EK3_DRAG_MCOEF", 0, REAL32, 0, 1),
        ParamSpec("BATT_MONITOR", 4, INT8, 0, 30),
        ParamSpec("BATT_CAPACITY", 5000, INT32, 0, 1_000_000),
        ParamSpec("BATT_LOW_VOLT", 14.0, REAL32, 0, 100),
        ParamSpec("BATT_CRT_VOLT", 13.6, REAL32, 0, 100),
        ParamSpec("BATT_FS_LOW_ACT", 0, INT8, 0, 6),
        ParamSpec("BATT_FS_CRT_ACT", 0, INT8, 0, 6),
        # the failsafes' and the fence's parameters, at ArduCopter 4.5.5 SITL's defaults (read
        # from it): held and reported, so a ground station's preflight sees what it would see
        # on ArduCopter; the failsafes themselves are not simulated yet (issue 19, item 4)
        ParamSpec("FS_GCS_ENABLE", 0, INT8),
        ParamSpec("FS_GCS_TIMEOUT", 5, REAL32),
        ParamSpec("FS_THR_ENABLE", 1, INT8),
        ParamSpec("FS_THR_VALUE", 975, INT16),
        ParamSpec("FS_EKF_ACTION", 1, INT8),
        ParamSpec("FS_EKF_THRESH", 0.8, REAL32),
        ParamSpec("FS_OPTIONS", 16, INT32),
        ParamSpec("FS_DR_ENABLE", 2, INT8),
        ParamSpec("FS_DR_TIMEOUT", 30, INT16),
        ParamSpec("FS_CRASH_CHECK", 1, INT8),
        ParamSpec("FS_VIBE_ENABLE", 1, INT8),
        ParamSpec("RTL_CLIMB_MIN", 0, INT16),
        ParamSpec("RTL_LOIT_TIME", 5000, INT32),
        ParamSpec("LAND_ALT_LOW", 1000, INT16),
        ParamSpec("FENCE_TYPE", 7, INT8),
        ParamSpec("FENCE_ACTION", 1, INT8),
        ParamSpec("FENCE_ALT_MAX", 100, REAL32),
        ParamSpec("FENCE_ALT_MIN", -10, REAL32),
        ParamSpec("FENCE_MARGIN", 2, REAL32),
        ParamSpec("FENCE_RADIUS", 150, REAL32),
        ParamSpec("FENCE_TOTAL", 0, INT8),
        ParamSpec("FENCE_AUTOENABLE", 0, INT8),
        ParamSpec("FENCE_OPTIONS", 1, INT16),
        ParamSpec("BATT_LOW_MAH", 0, REAL32),
        ParamSpec("BATT_CRT_MAH", 0, REAL32),
        ParamSpec("BATT_LOW_TIMER", 10, INT8),
        ParamSpec("BATT_FS_VOLTSRC", 0, INT8),
        ParamSpec("SIM_SPEEDUP", 1, REAL32, read_only=True),
        ParamSpec("SIM_WIND_SPD", 0, REAL32, 0, 100),
        ParamSpec("SIM_WIND_DIR", 0, REAL32, -360, 360),
        ParamSpec("SIM_WIND_TURB", 0, REAL32, 0, 50),
        ParamSpec("SIM_GPS_NOISE", 0, REAL32, 0, 100),
    ]


def _as_float32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


class Params:
    """One vehicle's parameter values, with a change hook ``on_change(name, value)``."""

    def __init__(self, specs: list[ParamSpec], on_change: Callable[[str, float], None]) -> None:
        self._specs = specs
        self._index = {s.name: i for i, s in enumerate(specs)}
        self._values = [float(s.default) for s in specs]
        self._on_change = on_change

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def init(self, name: str, value: float) -> None:
        """Set a value without validation or hooks (vehicle construction)."""
        self._values[self._index[name]] = float(value)

    def items(self) -> Iterator[tuple[int, ParamSpec, float]]:
        for i, spec in enumerate(self._specs):
            yield i, spec, self._values[i]

    def lookup(self, name: str, index: int) -> int | None:
        """Index of a parameter by name, or by ``index`` when ``index >= 0``."""
        if index >= 0:
            return index if index < len(self._specs) else None
        return self._index.get(name)

    def set(self, name: str, value: float) -> int | None:
        """Validate and set; returns the parameter index, or None for an unknown name."""
        i = self._index.get(name)
        if i is None:
            return None
        spec = self._specs[i]
        if spec.read_only or not math.isfinite(value):
            return i
        value = min(max(value, spec.lo), spec.hi)
        if spec.type in _INT_RANGE:
            lo, hi = _INT_RANGE[spec.type]
            value = float(min(max(round(value), lo), hi))
        else:
            value = _as_float32(value)
        if value != self._values[i]:
            self._values[i] = value
            self._on_change(name, value)
        return i

    def message(self, i: int) -> mavlink.MAVLink_param_value_message:
        spec = self._specs[i]
        return mavlink.MAVLink_param_value_message(
            spec.name.encode(), self._values[i], spec.type, len(self._specs), i
        )


def param_name(raw: bytes | str) -> str:
    """Normalise a ``param_id`` field (NUL-padded bytes in pymavlink) to a str."""
    if isinstance(raw, bytes):
        raw = raw.split(b"\x00", 1)[0].decode("ascii", "replace")
    return raw.rstrip("\x00")
