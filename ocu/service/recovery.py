"""After a restart: the OCU says once, as a ``recovered`` event, when every bound drone is
heard again (a position from its autopilot and a state from its agent), how many seconds after
the start that was, and how many were in the air. A fresh database has nothing to recover."""

from __future__ import annotations

import time

from ocu.fleet.fleet import Fleet
from ocu.service.bindings import Bindings
from ocu.service.drones import Drones
from ocu.service.events import EventLog


class Recovery:
    def __init__(
        self, *, restart: bool, started_at: float, fleet: Fleet, bindings: Bindings,
        drones: Drones, events: EventLog,
    ) -> None:  # fmt: skip
        self.done = not restart
        self.started_at = started_at
        self.fleet, self.bindings, self.drones, self.events = fleet, bindings, drones, events

    def expect(self) -> None:
        """At start: a bound airframe that stays silent after a restart is lost."""
        if not self.done:
            self.fleet.expect(sorted({s for _, s in self.bindings.items()}))

    def check(self) -> None:
        """Say ``recovered`` once every bound drone is heard again (call it often)."""
        if self.done:
            return
        states: dict[str, str] = {}
        for d, sysid in self.bindings.items():
            af = self.fleet.get(sysid)
            if af is None or af.lost or not af.position_time or af.agent.state_code is None:
                return
            states[str(d)] = af.agent.label
        self.done = True
        took = time.time() - self.started_at
        airborne = sum(1 for d in self.bindings.drones() if self.drones.in_flight(d))
        self.events.emit(
            "info", "recovered",
            f"fleet recovered {took:.1f} s after the restart: {len(states)} drones heard, "
            f"{airborne} in the air",
            data={"seconds": round(took, 3), "states": states},
        )  # fmt: skip
