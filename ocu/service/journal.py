"""The journal: what the fleet and the agents publish that the operator must read, written to
the event log (and so to the stream) in the operator's words, naming drone and airframe."""

from __future__ import annotations

from ocu.bus import AgentSaid, AirframeLost, AutopilotSaid
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog

#: an autopilot's same text from the same airframe is written once per this many seconds
#: (ArduCopter repeats a failing pre-arm check every 30 s, and the stand-in as often)
REPEAT_S = 60.0
WARNING = 4  #: MAV_SEVERITY_WARNING: autopilot texts this severe or worse are written
#: texts written whatever their severity: what the autopilot did on its own to a drone
ACTED = ("Fence Breached", "Failsafe", "failsafe")
KEPT = 1000  #: texts remembered beyond this: the ones older than REPEAT_S are forgotten


class Journal:
    def __init__(self, events: EventLog, bindings: Bindings) -> None:
        self.events, self.bindings = events, bindings
        self._written: dict[tuple[int, str], float] = {}  #: (airframe, text) -> when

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

    def on_autopilot(self, e: AutopilotSaid) -> None:
        """The autopilot's warnings and failsafes (MAV_SEVERITY 0-4, and a fence breach or a
        failsafe whatever it is filed as: ArduCopter says "Fence Breached" as a notice), once
        per REPEAT_S each. Its own decisions (a breach, a failsafe) are alarms."""
        acted = any(word in e.text for word in ACTED)
        if e.severity > WARNING and not acted:
            return
        sysid = e.airframe.sysid
        key = (sysid, e.text)
        last = self._written.get(key)
        if last is not None and e.at - last < REPEAT_S:
            return
        self._written[key] = e.at
        if len(self._written) > KEPT:  # texts carry figures ("used 1234 mAh"): keep it bounded
            self._written = {k: t for k, t in self._written.items() if e.at - t < REPEAT_S}
        level = "alarm" if acted or e.severity <= 2 else "warning"
        self.events.emit(
            level, "autopilot", f"{self.bindings.who(sysid)} autopilot: {e.text}",
            drone=self.bindings.drone_of(sysid), sysid=sysid,
        )  # fmt: skip
