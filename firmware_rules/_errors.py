"""The error base of the onboard package."""

from __future__ import annotations


class FirmwareError(Exception):
    """Base of every error raised by :mod:`firmware_rules`."""


class RuleError(FirmwareError, ValueError):
    """The flying rules were asked something outside the method (bad k, n, ID or waypoint)."""


class AgentConfigError(FirmwareError, ValueError):
    """The agent was given bad settings (CLI flags, config file, parameter values)."""


class LinkError(FirmwareError, OSError):
    """The connection to the autopilot could not be opened or used."""
