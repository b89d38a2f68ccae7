"""The agent's parameters and the MAVLink parameter protocol it serves on compid 191.

Every parameter is sent as ``MAV_PARAM_TYPE_REAL32`` (integers are exact in a float up to
2^24); read integer ones with ``round()``. The protocol follows the MAVLink parameter service:

- PARAM_REQUEST_LIST -> every PARAM_VALUE (param_index 0..count-1, param_count = count);
- PARAM_REQUEST_READ (by name, or by index when param_index >= 0) -> that PARAM_VALUE;
  unknown names/indices are not answered;
- PARAM_SET -> the PARAM_VALUE broadcast with the value now in force. A refused set (value
  out of range, not finite, or a layout parameter while the drone is flying) echoes the
  unchanged value and explains itself in a STATUSTEXT.

Requests are served when addressed to this system (or 0) and component 191 (or 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._errors import AgentConfigError

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    default: float
    lo: float
    hi: float
    integer: bool
    ground_only: bool  #: may only change while the drone is on the ground (not launched)
    doc: str


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("SWARM_ID", -1, -1, 65535, True, True, "swarm ID i (0..k-1); -1 = not set"),
    ParamSpec("SWARM_K", 0, 0, 65535, True, True, "drones k of its cell; 0 = not set"),
    ParamSpec("SWARM_N", 0, 0, 65535, True, True, "vertices n of its cell; 0 = not set"),
    ParamSpec("SWARM_VBASE", 0, 0, 65535, True, True, "vertices of the cells before its cell"),
    ParamSpec("SWARM_VTOTAL", 0, 0, 65535, True, True, "vertices of all cells; 0 = VBASE+N"),
    ParamSpec("SWARM_DBASE", 0, 0, 65535, True, True, "global index of its cell's drone 0"),
    ParamSpec("SWARM_RESERVE", 0.20, 0.0, 0.9, False, False, "battery fraction kept at landing"),
    ParamSpec("SWARM_RND_MARG", 1.15, 1.0, 5.0, False, False, "multiplier on a round's cost"),
    ParamSpec("SWARM_RTN_FAC", 2.0, 1.0, 10.0, False, False, "multiplier on the way back"),
    ParamSpec("SWARM_ACC_RAD", 0.5, 0.1, 50.0, False, False, "arrival radius, metres (3-D)"),
    ParamSpec("SWARM_BATT_MAH", 0, 0, 1e6, False, False, "capacity mAh; 0 = autopilot's"),
    ParamSpec("SWARM_BATT_WH", 0, 0, 1e5, False, False, "capacity Wh (for energy_consumed)"),
)
BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}

Send = Callable[[mavlink.MAVLink_message], None]
Notify = Callable[[int, str], None]  # (MAV_SEVERITY, text)


def param_name(raw: str | bytes) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else raw
    return text.split("\x00", 1)[0].strip()


def check_value(spec: ParamSpec, value: float) -> str | None:
    """Why ``value`` is not acceptable for ``spec``, or None."""
    if not math.isfinite(value):
        return f"{spec.name} must be a finite number"
    if not spec.lo <= value <= spec.hi:
        return f"{spec.name} must be within {spec.lo:g}..{spec.hi:g}, got {value:g}"
    if spec.integer and value != round(value):
        return f"{spec.name} must be a whole number, got {value:g}"
    return None


class Params:
    """Values of :data:`SPECS`, with validation. ``on_change(name, value)`` after each change."""

    def __init__(
        self,
        initial: Mapping[str, float] | None = None,
        on_change: Callable[[str, float], None] | None = None,
    ) -> None:
        self._values = {s.name: float(s.default) for s in SPECS}
        self.on_change = on_change
        for name, value in (initial or {}).items():
            spec = BY_NAME.get(name)
            if spec is None:
                raise AgentConfigError(f"unknown parameter {name!r} (known: {', '.join(BY_NAME)})")
            problem = check_value(spec, float(value))
            if problem:
                raise AgentConfigError(problem)
            self._values[name] = float(value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def whole(self, name: str) -> int:
        return round(self._values[name])

    def items(self) -> Iterator[tuple[int, str, float]]:
        for i, s in enumerate(SPECS):
            yield i, s.name, self._values[s.name]

    def set(self, name: str, value: float, *, flying: bool) -> str | None:
        """Set a value; the reason it was refused, or None. Unknown names raise KeyError."""
        spec = BY_NAME[name]
        problem = check_value(spec, value)
        if problem is None and spec.ground_only and flying and value != self._values[name]:
            problem = f"{name} can only change on the ground"
        if problem is not None:
            return problem
        if value != self._values[name]:
            self._values[name] = float(value)
            if self.on_change is not None:
                self.on_change(name, float(value))
        return None

    def message(self, index: int) -> mavlink.MAVLink_message:
        spec = SPECS[index]
        return mavlink.MAVLink_param_value_message(
            spec.name.encode(), self._values[spec.name], REAL32, len(SPECS), index
        )


class ParamServer:
    """Answers the parameter protocol for :class:`Params`."""

    def __init__(
        self, params: Params, *, send: Send, notify: Notify, flying: Callable[[], bool]
    ) -> None:
        self.params = params
        self._send = send
        self._notify = notify
        self._flying = flying

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for i, _, _ in self.params.items():
                self._send(self.params.message(i))
            return True
        if kind == "PARAM_REQUEST_READ":
            index = self._lookup(param_name(msg.param_id), int(msg.param_index))
            if index is not None:
                self._send(self.params.message(index))
            return True
        if kind == "PARAM_SET":
            name = param_name(msg.param_id)
            index = self._lookup(name, -1)
            if index is None:
                return True
            problem = self.params.set(name, float(msg.param_value), flying=self._flying())
            if problem is not None:
                self._notify(mavlink.MAV_SEVERITY_WARNING, f"param refused: {problem}")
            self._send(self.params.message(index))
            return True
        return False

    @staticmethod
    def _lookup(name: str, index: int) -> int | None:
        if index >= 0:
            return index if index < len(SPECS) else None
        spec = BY_NAME.get(name)
        return SPECS.index(spec) if spec is not None else None
