"""The OCU's in-process event bus: what happened, published once, heard by whoever needs it.

Who publishes what, and who listens (wired in :mod:`ocu.service.ocu`, nowhere else):

- :class:`PositionHeard`: the fleet, per position -> the safety watch
- :class:`AirframeLost`: the fleet's sweep -> the safety watch, the journal
- :class:`WaypointReached`: the agent decoder -> coverage (visits)
- :class:`AgentSaid`: the agent decoder -> the journal
- :class:`AutopilotSaid`: the fleet, each autopilot STATUSTEXT -> the journal
- :class:`PlanChanged`: the plan book -> the safety watch, the table pusher; a new plan also
  -> the bindings, the launch queue, coverage, the wind watch, and last the read snapshot
- :class:`LaunchFrom`: the launch queue, before each launch -> the safety watch (a spare
  launched where it stands is judged on the path measured from there, not its pad's)
- :class:`Rebound`: the binding registry (a spare replaced a drone's airframe) -> the read
  snapshot, remade at once: the answer to a replacement is never followed by a stale read

Delivery is synchronous, on the publisher's thread, in the order of subscription: a position
is checked before the next one is parsed, and a new plan reaches the safety watch before any
read sees it. A subscriber that raises is logged and skipped; it never breaks the publisher
(telemetry ingest) nor the other subscribers. The plan book publishes ``strict``: once every
subscriber has heard the change, the first failure is raised to the request that made it.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, TypeVar

if TYPE_CHECKING:
    from ocu.fleet.airframe import Airframe
    from ocu.summary import PlannedMission

log = logging.getLogger("ocu.bus")

E = TypeVar("E")


@dataclass(frozen=True, slots=True)
class PositionHeard:
    """A GLOBAL_POSITION_INT from an airframe's autopilot was taken into its state."""

    airframe: Airframe
    at: float


@dataclass(frozen=True, slots=True)
class AirframeLost:
    """An airframe fell silent for longer than the timeout (or never came back after a
    restart) and is now marked lost."""

    airframe: Airframe
    at: float
    silent_s: float  #: the timeout it exceeded


@dataclass(frozen=True, slots=True)
class WaypointReached:
    """An agent reported a waypoint-table seq reached (MISSION_ITEM_REACHED)."""

    airframe: Airframe
    seq: int
    at: float


@dataclass(frozen=True, slots=True)
class AgentSaid:
    """An agent's STATUSTEXT, whole (chunks joined)."""

    airframe: Airframe
    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class AutopilotSaid:
    """A STATUSTEXT from an airframe's autopilot (component 1): "Fence Breached", "PreArm:
    ...", "GCS Failsafe", a battery failsafe..."""

    airframe: Airframe
    severity: int
    text: str
    at: float


@dataclass(frozen=True, slots=True)
class PlanChanged:
    """The current plan is another one: an accepted vertex edit (the same drones, a new table
    to push) or a new plan (new drones, bindings and coverage)."""

    mission: PlannedMission
    cause: Literal["edit", "new"]


@dataclass(frozen=True, slots=True)
class LaunchFrom:
    """Airframe ``sysid`` is about to launch as drone ``drone`` from plan-view ENU point
    ``start`` (None: from the drone's pad, its certified access legs)."""

    sysid: int
    drone: int
    start: tuple[float, float] | None


@dataclass(frozen=True, slots=True)
class Rebound:
    """Drone ``drone`` is now flown by airframe ``sysid`` instead of ``old``."""

    drone: int
    sysid: int
    old: int


class Bus:
    """Typed publish/subscribe, in process. Subscribe once at wiring time; publish anywhere."""

    def __init__(self) -> None:
        self._subs: dict[type, tuple[Callable[[object], object], ...]] = {}
        self._lock = threading.Lock()

    def subscribe(self, kind: type[E], handler: Callable[[E], object]) -> None:
        with self._lock:  # copy-on-write: publishing never takes the lock
            self._subs[kind] = (*self._subs.get(kind, ()), handler)  # type: ignore[arg-type]

    def publish(self, event: object, *, strict: bool = False) -> None:
        """Deliver ``event`` to every subscriber of its type. A subscriber that raises is
        logged and the others still hear it; with ``strict`` the first error is raised after
        all have heard (a plan change whose follower failed must not be answered "ok")."""
        first: Exception | None = None
        for handler in self._subs.get(type(event), ()):
            try:
                handler(event)
            except Exception as exc:
                log.exception("%s handler %r", type(event).__name__, handler)
                first = first or exc
        if strict and first is not None:
            raise first

    def heard_by(self, kind: type) -> int:
        """How many subscribers ``kind`` has (the wiring test checks every event is heard)."""
        return len(self._subs.get(kind, ()))
