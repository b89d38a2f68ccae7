"""The corridor envelope: the cross-track error measured in flight, per wind speed.

The certificate demands ``separation + 2 x corridor`` between legs; the corridor is only as
true as the flight that keeps inside it. ``ocu envelope`` flies an airframe profile (autopilot,
agent, speeds) through winds from calm to a limit, with gusts and GPS noise, and writes this
file: per wind speed the p99, p99.9 and maximum distance of the true position from the planned
leg. A mission states the strongest wind it flies in (``wind_limit_mps``); given an envelope,
``ocu plan`` and ``ocu serve`` accept its ``corridor_m`` only if it covers the largest
excursion measured at any wind up to that limit, and only if the envelope was measured that
far (an envelope that stops short of the limit says nothing about the winds beyond it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ocu.errors import ConfigError, CorridorError

KIND: Literal["circulant-swarm corridor envelope"] = "circulant-swarm corridor envelope"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class WindRow(_Model):
    """Cross-track figures flown at one steady wind speed."""

    wind_mps: float = Field(ge=0.0)
    p99_m: float = Field(ge=0.0)
    p999_m: float = Field(ge=0.0)
    max_m: float = Field(ge=0.0)
    fraction_outside: float = Field(ge=0.0, le=1.0, description="of the corridor flown with")
    seconds_tracked: float = Field(gt=0.0)


class Envelope(_Model):
    """A measured envelope (the file ``ocu envelope`` writes)."""

    kind: Literal["circulant-swarm corridor envelope"] = KIND
    version: Literal[1] = 1
    autopilot: str = Field(description="what flew: the sitl stand-in or ArduCopter SITL")
    mission: str = Field(description="the mission whose legs were flown")
    gust_mps: float = Field(ge=0.0)
    gps_noise_m: float = Field(ge=0.0, description="GPS error (1-sigma) the airframes had")
    corridor_flown_m: float = Field(ge=0.0, description="the corridor of the mission flown")
    winds: tuple[WindRow, ...] = Field(min_length=1)

    @property
    def max_wind_mps(self) -> float:
        return max(r.wind_mps for r in self.winds)

    def required_corridor(self, wind_limit_mps: float) -> tuple[float, WindRow]:
        """The corridor the flight needs up to ``wind_limit_mps``: the largest excursion of any
        row measured at or below it, with that row. Refused if the envelope stops short."""
        if wind_limit_mps > self.max_wind_mps + 1e-9:
            raise CorridorError(
                f"the corridor envelope was measured up to {self.max_wind_mps:g} m/s of wind, "
                f"but the mission flies in up to {wind_limit_mps:g} m/s (wind_limit_mps): "
                f"measure it further (ocu envelope --wind-max {wind_limit_mps:g}) or lower "
                "wind_limit_mps"
            )
        rows = [r for r in self.winds if r.wind_mps <= wind_limit_mps + 1e-9]
        worst = max(rows, key=lambda r: r.max_m)
        return worst.max_m, worst


def load_envelope(path: Path) -> Envelope:
    """Read an envelope file; a clear :class:`ConfigError` if it is missing or not one."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"envelope file {path} does not exist (make one: ocu envelope)") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"envelope file {path} is not readable JSON: {exc}") from None
    try:
        return Envelope.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"]) or "the file"
        raise ConfigError(
            f"{path} is not a corridor envelope ({where}: {first['msg']}); "
            "write one with: ocu envelope"
        ) from None


def check_corridor(corridor_m: float, wind_limit_mps: float, envelope: Envelope) -> float:
    """Raise :class:`CorridorError` unless ``corridor_m`` covers the measured flight up to the
    wind limit; return the measured figure."""
    needed, row = envelope.required_corridor(wind_limit_mps)
    if corridor_m + 1e-9 < needed:
        raise CorridorError(
            f"corridor_m = {corridor_m:g} m is narrower than the flight measured: up to "
            f"{needed:.2f} m off the planned leg at {row.wind_mps:g} m/s of wind (p99.9 "
            f"{row.p999_m:.2f} m; {envelope.autopilot}, gusts {envelope.gust_mps:g} m/s, GPS "
            f"error {envelope.gps_noise_m:g} m). Use corridor_m >= {_round_up(needed):g} (the "
            "certificate then needs separation + 2 x that), or lower wind_limit_mps"
        )
    return needed


def _round_up(x: float) -> float:
    """``x`` rounded up to the next 0.1 m."""
    return -(-round(x * 1000) // 100) / 10.0
