"""One airframe (a MAVLink system) as the OCU last heard it: autopilot and onboard agent."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil

#: ArduCopter custom modes by number (the HEARTBEAT's custom_mode)
COPTER_MODES: dict[int, str] = dict(mavutil.mode_mapping_acm)


@dataclass
class AgentStatus:
    """What the onboard agent (compid 191) reports about itself."""

    state: str = "unknown"
    swarm_id: int | None = None
    leg_from: int | None = None  #: waypoint-table seq the current leg started at
    leg_to: int | None = None  #: waypoint-table seq it flies to
    energy_left_wh: float | None = None
    energy_per_round_wh: float | None = None
    rounds_left: float | None = None
    table_ok: bool | None = None
    last_seen: float = 0.0


@dataclass
class Airframe:
    """Autopilot telemetry and agent status of one system id."""

    sysid: int
    first_seen: float
    last_seen: float = 0.0
    mode: str = "UNKNOWN"
    custom_mode: int = -1
    armed: bool = False
    system_status: int = 0
    lat: float | None = None
    lon: float | None = None
    alt_rel_m: float | None = None
    heading_deg: float | None = None
    velocity_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gps_fix: int = 0
    battery_pct: int | None = None
    voltage_v: float | None = None
    energy_used_j: float | None = None
    landed_state: int = 0
    position_time: float = 0.0
    lost: bool = False
    agent: AgentStatus = field(default_factory=AgentStatus)

    def json(self) -> dict[str, Any]:
        return {
            "sysid": self.sysid,
            "last_seen": self.last_seen,
            "lost": self.lost,
            "mode": self.mode,
            "armed": self.armed,
            "gps_fix": self.gps_fix,
            "lat": self.lat,
            "lon": self.lon,
            "alt_rel_m": self.alt_rel_m,
            "heading_deg": self.heading_deg,
            "velocity_mps": list(self.velocity_mps),
            "battery_pct": self.battery_pct,
            "voltage_v": self.voltage_v,
            "energy_used_j": self.energy_used_j,
            "landed_state": self.landed_state,
            "agent": {
                "state": self.agent.state,
                "swarm_id": self.agent.swarm_id,
                "leg_from": self.agent.leg_from,
                "leg_to": self.agent.leg_to,
                "energy_left_wh": self.agent.energy_left_wh,
                "energy_per_round_wh": self.agent.energy_per_round_wh,
                "rounds_left": self.agent.rounds_left,
                "last_seen": self.agent.last_seen,
            },
        }
