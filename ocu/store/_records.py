"""Rows of the OCU database as typed records."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class PlanRecord:
    id: int
    created_at: float
    config: dict[str, Any]  #: MissionConfig as JSON


@dataclass(frozen=True, slots=True)
class EditRecord:
    id: int
    plan_id: int
    at: float
    cell: int
    vertex: int
    lat: float
    lon: float
    accepted: bool
    reason: str
    min_m: float | None


@dataclass(frozen=True, slots=True)
class Binding:
    """Airframe (MAVLink system id) flying a swarm ID of a cell."""

    drone: int  #: global drone index (cell first drone + swarm ID)
    sysid: int
    bound_at: float


@dataclass(frozen=True, slots=True)
class CommandRecord:
    id: int
    at: float
    kind: str
    drone: int | None
    sysid: int | None
    status: str  #: "pending", "accepted", "failed"
    detail: str


@dataclass(frozen=True, slots=True)
class Event:
    id: int
    at: float
    level: str  #: "info", "warning", "alarm"
    kind: str
    message: str
    drone: int | None = None
    sysid: int | None = None
    data: dict[str, Any] | None = None

    def json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "at": self.at,
            "level": self.level,
            "kind": self.kind,
            "message": self.message,
            "drone": self.drone,
            "sysid": self.sysid,
            "data": self.data,
        }
