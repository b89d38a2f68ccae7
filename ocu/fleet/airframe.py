"""One airframe (a MAVLink system) as the OCU last heard it: autopilot and onboard agent."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil

from firmware_rules import AgentState

#: ArduCopter custom modes by number (the HEARTBEAT's custom_mode)
COPTER_MODES: dict[int, str] = dict(mavutil.mode_mapping_acm)


@dataclass
class AgentStatus:
    """What the onboard agent (compid 191) reports about itself."""

    state: AgentState | None = None  #: None until the agent's first HEARTBEAT
    state_code: int | None = None  #: the raw custom_mode, also for a value no AgentState has
    swarm_id: int | None = None
    leg_from: int | None = None  #: waypoint-table seq the current leg started at
    leg_to: int | None = None  #: waypoint-table seq it flies to
    leg_rule: int | None = None  #: the flying rule (1-5) that chose the leg
    rounds: int | None = None  #: rounds completed this flight
    table_crc: int | None = None  #: CRC-32 of the table in force
    table_pending: bool = False  #: a newer table waits for the next leg boundary
    stop_pending: bool = False
    energy_left: float | None = None  #: battery left, fraction of capacity
    energy_round: float | None = None  #: cost of one round, fraction
    energy_back: float | None = None  #: cost of the way back and landing, fraction
    energy_need: float | None = None  #: what continuing at i^1 needs, fraction
    last_seen: float = 0.0
    #: when its SWARM_ID was last heard (0: never; the report's values come when they change)
    identified: float = 0.0

    @property
    def label(self) -> str:
        """The state as JSON and the event log say it: ``flying``, ``unknown`` (never heard),
        ``state_<n>`` (a value this OCU does not know)."""
        if self.state is not None:
            return self.state.label
        return "unknown" if self.state_code is None else f"state_{self.state_code}"

    @property
    def in_flight(self) -> bool:
        """See :attr:`firmware_rules.AgentState.in_flight`; False while the state is unknown."""
        return self.state is not None and self.state.in_flight

    def json(self) -> dict[str, Any]:
        out = {k: v for k, v in self.__dict__.items() if k not in ("state", "state_code")}
        return {"state": self.label, **out}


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
    wind_mps: float | None = None  #: the autopilot's wind estimate (WIND)
    wind_from_deg: float | None = None  #: where that wind blows from
    wind_time: float | None = None
    lost: bool = False
    autopilot: int | None = None  #: MAV_AUTOPILOT of its HEARTBEAT
    preflight: dict[str, Any] | None = None  #: its preflight verdict (ocu.preflight.check)
    #: message id -> when the autopilot last sent it (what it streams to the OCU)
    seen: dict[int, float] = field(default_factory=dict)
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
            "wind_mps": self.wind_mps,
            "wind_from_deg": self.wind_from_deg,
            "agent": self.agent.json(),
            "preflight": self.preflight,
        }
