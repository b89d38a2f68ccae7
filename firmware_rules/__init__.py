"""Onboard software: the flying rules 1-5 (pure) and, later, the agent that flies them.

Identical on every drone except the swarm ID. Depends on nothing else of this project.
"""

from firmware_rules._errors import FirmwareError, RuleError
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
from firmware_rules._waypoint import Level, Waypoint, maintenance

__all__ = [
    "FirmwareError",
    "Level",
    "Rule",
    "RuleError",
    "Step",
    "Waypoint",
    "check_swarm",
    "cycle",
    "high_owner",
    "low_owner",
    "maintenance",
    "next_step",
    "next_waypoint",
]
