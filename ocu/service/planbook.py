"""The plan book: the current plan, its certificate and its edit history (Algorithm 1, 1-4).

Persisted as the mission configuration plus the accepted edits, replayed on start, so a
restarted OCU has exactly the plan it had. Every change of the current plan is published as
:class:`~ocu.bus.PlanChanged`, one change at a time and in the order they happened:
whoever depends on the plan follows it from there; nobody is called by hand.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from ocu.bus import Bus, PlanChanged
from ocu.config import MissionConfig
from ocu.errors import CertificateError, Conflict
from ocu.planning.plan import build_plan
from ocu.safety.clearance import Clearance
from ocu.safety.edit import EditVerdict, check_move
from ocu.safety.envelope import Envelope, check_corridor
from ocu.service.document import Document
from ocu.service.events import EventLog
from ocu.store import Database
from ocu.summary import PlannedMission


class PlanBook:
    """Owns the current :class:`PlannedMission`; all changes go through here."""

    def __init__(
        self, db: Database, events: EventLog, default: MissionConfig,
        envelope: Envelope | None = None, bus: Bus | None = None,
    ) -> None:  # fmt: skip
        self._db = db
        self._events = events
        self._bus = bus if bus is not None else Bus()
        self.envelope = envelope  #: the measured corridor every plan's corridor_m must cover
        self._lock = threading.RLock()  #: the current plan (held briefly; readers take it)
        #: changes and their PlanChanged, in order; taken before _lock, and the subscribers
        #: run with it held but not _lock (they read the plan, from other threads too)
        self._announce = threading.RLock()
        self._checking = threading.Lock()  #: one new plan is checked at a time
        record = db.current_plan()
        if record is None:
            record = db.add_plan(default.model_dump(mode="json"))
            events.emit("info", "plan", f"plan {record.id} created from the mission file")
        self.plan_id = record.id
        cfg = MissionConfig.model_validate(record.config)
        self.check_corridor(cfg)
        cert = Clearance.build(build_plan(cfg))
        for edit in db.edits(record.id, accepted_only=True):
            cert = check_move(
                cert, cell=edit.cell, vertex=edit.vertex, lat=edit.lat, lon=edit.lon
            ).clearance
        self._mission = PlannedMission.of(cert.plan, cert)
        #: renderings of one plan version, replaced as one value (peek reads it without a lock)
        self._cache: tuple[PlannedMission | None, dict[str, Document]] = (None, {})

    def cached(self, name: str, make: Callable[[], bytes]) -> Document:
        """A rendering of the current plan (``make`` gives its JSON), made once per plan
        version."""
        with self._lock:
            if self._cache[0] is not self._mission:
                self._cache = (self._mission, {})
            hit = self._cache[1].get(name)
            if hit is None:
                hit = self._cache[1][name] = Document.of(make())
            return hit

    def peek(self, name: str) -> Document | None:
        """The rendering if it is made for the current plan already; never waits (an edit
        being checked holds the plan's lock for as long as its certificate takes)."""
        version, docs = self._cache
        return docs.get(name) if version is self._mission else None

    @property
    def mission(self) -> PlannedMission:
        """The current plan. Never waits: replacing it is one reference assignment, and an edit
        being checked holds the lock for as long as its certificate takes (the API's event
        loop reads this)."""
        return self._mission

    def move_vertex(self, *, cell: int, vertex: int, lat: float, lon: float) -> EditVerdict:
        """Run the edit check; an accepted edit becomes the current plan. Both are recorded."""
        with self._announce:
            with self._lock:
                verdict = check_move(
                    self._mission.clearance, cell=cell, vertex=vertex, lat=lat, lon=lon
                )
                self._db.add_edit(
                    self.plan_id, cell=cell, vertex=vertex, lat=lat, lon=lon,
                    accepted=verdict.accepted, reason=verdict.reason, min_m=verdict.report.min_m,
                )  # fmt: skip
                data = {"cell": cell, "vertex": vertex, "lat": lat, "lon": lon}
                data["min_m"] = verdict.report.min_m
                if verdict.accepted:
                    self._mission = PlannedMission.of(verdict.plan, verdict.clearance)
                    text = f"vertex {vertex} moved: {verdict.reason}"
                    self._events.emit("info", "edit", text, data=data)
                else:
                    text = f"vertex {vertex} not moved: {verdict.reason}"
                    self._events.emit("warning", "edit_rejected", text, data=data)
                mission = self._mission
            if verdict.accepted:
                self._bus.publish(PlanChanged(mission, "edit"), strict=True)
            return verdict

    def replace_plan(self, config: MissionConfig) -> PlannedMission:
        """Make a new plan (the caller has checked that nothing flies). Refuses failing plans,
        and a corridor narrower than the measured envelope. One new plan is checked at a
        time: a second one meanwhile is refused at once (a client cannot stack up checks)."""
        self.check_corridor(config)
        if not self._checking.acquire(blocking=False):
            raise Conflict("another new plan is being checked right now: send this one when "
                           "that one is answered")  # fmt: skip
        try:
            mission = PlannedMission.of(build_plan(config))
        finally:
            self._checking.release()
        if not mission.report.ok:
            raise CertificateError(
                f"the new plan fails its certificate: {mission.report.verdict()}"
            )
        with self._announce:
            with self._lock:
                record = self._db.add_plan(config.model_dump(mode="json"))
                self._db.clear_flight_state()
                self.plan_id = record.id
                self._mission = mission
            self._events.emit(
                "info", "plan", f"plan {record.id} created: {mission.report.verdict()}"
            )
            self._bus.publish(PlanChanged(mission, "new"), strict=True)
        return mission

    def check_corridor(self, config: MissionConfig) -> None:
        """Refuse (CorridorError, HTTP 409) a corridor narrower than the measured flight."""
        if self.envelope is not None:
            check_corridor(config.corridor_m, config.wind_limit_mps, self.envelope)

    def config_json(self) -> dict[str, Any]:
        return self.mission.plan.config.model_dump(mode="json")
