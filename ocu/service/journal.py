"""The journal: what the fleet and the agents publish that the operator must read, written to
the event log (and so to the stream) in the operator's words, naming drone and airframe."""

from __future__ import annotations

from ocu.bus import AgentSaid, AirframeLost
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog


class Journal:
    def __init__(self, events: EventLog, bindings: Bindings) -> None:
        self.events, self.bindings = events, bindings

    def on_lost(self, e: AirframeLost) -> None:
        sysid = e.airframe.sysid
        self.events.emit(
            "alarm", "lost", f"{self.bindings.who(sysid)} silent for {e.silent_s:g} s: marked lost",
            drone=self.bindings.drone_of(sysid), sysid=sysid,
        )  # fmt: skip

    def on_said(self, e: AgentSaid) -> None:
        """MAV_SEVERITY 0-2 are alarms, 3-4 warnings, 5-7 information."""
        level = "info" if e.severity >= 5 else ("warning" if e.severity >= 3 else "alarm")
        sysid = e.airframe.sysid
        self.events.emit(level, "agent", e.text, drone=self.bindings.drone_of(sysid), sysid=sysid)
