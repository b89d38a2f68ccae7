"""The error base of the SITL package and its few specialisations."""

from __future__ import annotations


class SitlError(Exception):
    """Base of every error raised by :mod:`sitl`."""


class ConfigError(SitlError, ValueError):
    """A swarm or vehicle configuration (CLI, API or config file) is invalid."""


class ControlError(SitlError):
    """A fault or control request cannot be carried out (unknown vehicle, bad argument...)."""
