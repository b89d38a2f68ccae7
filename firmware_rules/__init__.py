"""Onboard software: the flying rules 1-5 (pure), the energy decision, and the agent that flies
one drone's cycle through its autopilot (``python -m firmware_rules``, or :class:`Agent`).

Identical on every drone except the swarm ID. Depends on nothing else of this project. The
agent's wire contract (parameters, table layout, commands, state report) is documented in
:mod:`firmware_rules._params`, :mod:`firmware_rules._table`, :mod:`firmware_rules._commands`,
:mod:`firmware_rules._mission_server` and :mod:`firmware_rules._report`.
"""

from firmware_rules._agent import Agent, state_name
from firmware_rules._commands import LAND_NOW, LAUNCH, RETURN_NOW, STOP
from firmware_rules._config import load_config
from firmware_rules._energy import (
    BatteryReading,
    EnergyLog,
    EnergyPolicy,
    Estimate,
    LegShape,
    Source,
    another_round,
    best_source,
    estimate,
    meter,
    preflight_ok,
    used_fraction,
)
from firmware_rules._errors import AgentConfigError, FirmwareError, LinkError, RuleError
from firmware_rules._params import SPECS as PARAMETERS
from firmware_rules._params import ParamSpec
from firmware_rules._report import FLOAT_EVERY_S as REPORT_FLOAT_EVERY_S
from firmware_rules._report import REFRESH_S as REPORT_REFRESH_S
from firmware_rules._report import TEXT_BYTES as STATUSTEXT_BYTES
from firmware_rules._report import Status
from firmware_rules._rules import (
    Rule,
    Step,
    check_swarm,
    cycle,
    high_owner,
    low_owner,
    next_step,
    next_waypoint,
)
from firmware_rules._signing import advance as advance_signing
from firmware_rules._signing import (
    check_signatures,
    enable_signing,
    load_signing_key,
    signing_now,
)
from firmware_rules._state import AgentState
from firmware_rules._table import Item as TableItem
from firmware_rules._table import Layout, Table, table_crc
from firmware_rules._track import MIN_SPEED as MIN_TRACK_SPEED
from firmware_rules._track import Limits as TrackLimits
from firmware_rules._track import Track
from firmware_rules._waypoint import Level, Waypoint, maintenance

__all__ = [
    "LAND_NOW",
    "LAUNCH",
    "MIN_TRACK_SPEED",
    "PARAMETERS",
    "REPORT_FLOAT_EVERY_S",
    "REPORT_REFRESH_S",
    "RETURN_NOW",
    "STATUSTEXT_BYTES",
    "STOP",
    "Agent",
    "AgentConfigError",
    "AgentState",
    "BatteryReading",
    "EnergyLog",
    "EnergyPolicy",
    "Estimate",
    "FirmwareError",
    "Layout",
    "LegShape",
    "Level",
    "LinkError",
    "ParamSpec",
    "Rule",
    "RuleError",
    "Source",
    "Status",
    "Step",
    "Table",
    "TableItem",
    "Track",
    "TrackLimits",
    "Waypoint",
    "advance_signing",
    "another_round",
    "best_source",
    "check_signatures",
    "check_swarm",
    "cycle",
    "enable_signing",
    "estimate",
    "high_owner",
    "load_config",
    "load_signing_key",
    "low_owner",
    "maintenance",
    "meter",
    "next_step",
    "next_waypoint",
    "preflight_ok",
    "signing_now",
    "state_name",
    "table_crc",
    "used_fraction",
]
