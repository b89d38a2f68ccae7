"""Every error the ground package raises on purpose, in one tree.

Each carries a message that says what is wrong and how to fix it; the CLI prints it and exits 2,
and the REST API answers with the class's own ``status`` and the same text as ``detail``::

    OcuError                      400  the base: a request the OCU cannot carry out
    ├── ConfigError               422  a mission file, option or request field is invalid
    ├── PlanError                 422  the inputs cannot make a plan (k/n, altitudes, area...)
    │   ├── CertificateError      422  the plan was built but fails its clearance certificate
    │   └── NotInPlan             404  a cell, vertex or drone the plan does not have
    ├── Conflict                  409  not in the current state (drones fly, a check runs...)
    │   ├── PlanConflict          409  a plan change that cannot be made now
    │   ├── CorridorError         409  a corridor narrower than the flight measured
    │   └── PreflightRefused      409  an airframe's failsafe parameters fail the safe profile
    ├── DroneError                502  a drone refused or did not answer (the OCU is a gateway)
    │   ├── CommandError          502  a COMMAND_LONG or PARAM_SET refused or not acknowledged
    │   ├── MissionPushError      502  a waypoint-table push failed (names system and item)
    │   └── CommandRefused        502  an operator command the drone did not carry out
    │       └── AgentSilent       503  the drone's onboard agent is not heard: nothing was sent
    └── StoreError                503  the state file (SQLite) cannot be read or written

Errors nobody raised on purpose are bugs: the API answers them 500 and the log has the trace.
"""

from __future__ import annotations

from typing import ClassVar


class OcuError(Exception):
    """Base of every deliberate OCU error."""

    status: ClassVar[int] = 400


class ConfigError(OcuError, ValueError):
    """A mission file or option is invalid."""

    status = 422


class PlanError(OcuError, ValueError):
    """The inputs cannot make a plan (bad k/n, altitudes, area...)."""

    status = 422


class CertificateError(PlanError):
    """The plan was built but fails the clearance certificate."""


class NotInPlan(PlanError):
    """A cell, vertex or drone that the plan does not have."""

    status = 404


class Conflict(OcuError):
    """A request that cannot be carried out in the current state (HTTP 409)."""

    status = 409


class PlanConflict(Conflict):
    """A plan change that cannot be made now (e.g. a new plan while drones fly)."""


class CorridorError(Conflict):
    """A mission's corridor is narrower than the flight measured (CLI exit 2, HTTP 409)."""


class PreflightRefused(Conflict):
    """An airframe's parameters fail the mission's safe profile: it may not launch."""


class DroneError(OcuError):
    """A drone (behind the OCU, which is its gateway) refused or did not answer."""

    status = 502


class CommandError(DroneError):
    """A command or parameter was refused or not answered."""


class MissionPushError(DroneError):
    """A table push failed: names the system, component and item."""

    def __init__(
        self,
        sysid: int,
        compid: int,
        item: int | None,
        reason: str,
        *,
        what: str = "waypoint table",
    ) -> None:
        where = f"item {item}: " if item is not None else ""
        super().__init__(
            f"pushing the {what} to system {sysid} component {compid}: {where}{reason}"
        )
        self.sysid, self.compid, self.item, self.reason = sysid, compid, item, reason


class CommandRefused(DroneError):
    """A drone refused or did not answer a command (the reason says which and why)."""


class AgentSilent(CommandRefused):
    """The drone's onboard agent is not heard: nothing was sent to it."""

    status = 503


class StoreError(OcuError):
    """The database file cannot be used."""

    status = 503
