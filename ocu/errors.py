"""The error base of the ground package: every error the OCU raises on purpose derives from it.

Each carries a message that says what is wrong and how to fix it; the CLI prints it and exits 2,
the REST API turns it into a 4xx with the same text.
"""

from __future__ import annotations


class OcuError(Exception):
    """Base of every deliberate OCU error."""


class ConfigError(OcuError, ValueError):
    """A mission file or option is invalid."""


class PlanError(OcuError, ValueError):
    """The inputs cannot make a plan (bad k/n, altitudes, area...)."""


class CertificateError(PlanError):
    """The plan was built but fails the clearance certificate."""


class Conflict(OcuError):
    """A request that cannot be carried out in the current state (HTTP 409)."""
