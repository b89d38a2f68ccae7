"""Time division at the maintenance site (Algorithm 1, step 5): drones whose launch/landing
legs conflict (the certificate's ``access_conflicts``: too close for the separation when both
are on them) are never on those legs at once. A drone is on them while its agent is waiting
for GPS, arming, taking off, returning or landing, and for its access time after its launch
was sent (until its agent says it is up)."""

from __future__ import annotations

from firmware_rules import AgentState
from ocu.service.drones import Drones
from ocu.service.planbook import PlanBook

ON_ACCESS = frozenset({
    AgentState.WAITING_GPS, AgentState.ARMING, AgentState.TAKING_OFF, AgentState.RETURNING,
    AgentState.LANDING,
})  # fmt: skip
MARGIN_S = 1.0  #: wall seconds added to a launched drone's access time


class AccessLegs:
    def __init__(self, planbook: PlanBook, drones: Drones, time_scale: float) -> None:
        self.planbook, self.drones, self.time_scale = planbook, drones, time_scale
        self._launched_at: dict[int, float] = {}
        self._table: tuple[object, dict[int, set[int]]] = (None, {})

    def launched(self, drone: int, at: float) -> None:
        """Its launch was sent at ``at`` (wall seconds): on its launch legs from now."""
        self._launched_at[drone] = at

    def conflicts(self) -> dict[int, set[int]]:
        """Drone -> drones whose launch/landing legs conflict with its own (this plan)."""
        mission = self.planbook.mission
        if self._table[0] is not mission:
            table: dict[int, set[int]] = {}
            for a, b in mission.clearance.access_conflicts():
                table.setdefault(a, set()).add(b)
                table.setdefault(b, set()).add(a)
            self._table = (mission, table)
        return self._table[1]

    def busy(self, drone: int, starting: set[int], now: float) -> bool:
        """Is a drone that conflicts with ``drone`` on its access legs, or ``starting`` now?"""
        others = self.conflicts().get(drone, set())
        if not others:
            return False
        access = {x.drone: x.access_s for x in self.planbook.mission.schedule.slots}
        return any(
            o in starting
            or self.drones.state(o) in ON_ACCESS
            or now - self._launched_at.get(o, -1e18)
            < access.get(o, 0.0) / self.time_scale + MARGIN_S
            for o in others
        )
