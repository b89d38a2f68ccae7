"""The OCU service object: owns the database, plan book, links, fleet and Algorithm 1.

Routes call its methods; its background thread watches the fleet (lost airframes) and runs
the launch schedule. Everything it decides is written to the event log. After a restart (the
log holds an earlier run) it says once, as a ``recovered`` event, when every bound drone is
heard again and how many seconds after the start that was.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from firmware_rules import signing_now
from ocu.config import MissionConfig
from ocu.errors import PlanConflict
from ocu.fleet.agent_link import AgentDecoder
from ocu.fleet.airframe import Airframe
from ocu.fleet.coverage import Coverage
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.safety.edit import EditVerdict
from ocu.safety.envelope import load_envelope
from ocu.service.controller import Controller
from ocu.service.events import EventLog
from ocu.service.maintenance import Recharger, SitlRecharger
from ocu.service.planbook import PlanBook
from ocu.service.safety import SafetyWatch
from ocu.service.snapshot import Snapshot
from ocu.service.telemetry import STATUS_STREAMS, TelemetryRates
from ocu.service.wind import WindWatch
from ocu.settings import ServiceSettings
from ocu.store import Database

log = logging.getLogger("ocu.service")


class OcuService:
    def __init__(self, settings: ServiceSettings, mission: MissionConfig) -> None:
        self.settings = settings
        self.started_at = time.time()
        self.db = Database(settings.db_path)
        self.events = EventLog(self.db)
        self._recovered = not self.db.events(limit=1)  #: a fresh database: nothing to recover
        envelope = load_envelope(settings.envelope) if settings.envelope else None
        self.planbook = PlanBook(self.db, self.events, mission, envelope)
        decoder = AgentDecoder(reached=self._reached, said=self._said)
        self.fleet = Fleet(lost_after_s=settings.lost_after_s, agent_handler=decoder)
        self.coverage = Coverage(
            self.db, self._vertex_keys(), time_scale=self.settings.time_scale, since=time.time()
        )
        self.hub = LinkHub(
            settings.mavlink,
            sysid=settings.gcs_sysid,
            tlog=settings.tlog,
            heartbeat_hz=settings.heartbeat_hz,
        )
        self.hub.add_listener(self.fleet.handle)
        self._signing = settings.signing_key()
        self._signing_saved = 0.0
        if self._signing is not None:
            stored = int(self.db.get_meta("signing_timestamp") or 0)
            stamp = max(stored + 100_000, signing_now())  # +1 s: never reuse a timestamp
            for link_id, ep in enumerate(self.hub.endpoints):
                ep.setup_signing(self._signing, link_id=link_id, timestamp=stamp)
        recharger: Recharger = Recharger()
        if settings.recharger and settings.recharger.startswith("sitl:"):
            recharger = SitlRecharger(settings.recharger.removeprefix("sitl:"))
        self.controller = Controller(
            hub=self.hub,
            fleet=self.fleet,
            planbook=self.planbook,
            db=self.db,
            events=self.events,
            recharger=recharger,
            persistent=settings.persistent,
            bindings=self._initial_bindings(),
            time_scale=settings.time_scale,
            launch_hold=lambda: self.wind.held(),
        )
        cfg = self.planbook.mission.plan.config
        self.wind = WindWatch(
            hub=self.hub, fleet=self.fleet, events=self.events, limit_mps=cfg.wind_limit_mps,
            action=cfg.wind_action, drone_of=self.controller.drone_of,
            time_scale=settings.time_scale,
            return_all=lambda: threading.Thread(
                target=self.controller.return_now, name="ocu wind return", daemon=True
            ).start(),
        )  # fmt: skip
        self.telemetry = TelemetryRates(hub=self.hub, fleet=self.fleet, streams=STATUS_STREAMS)
        self.safety = SafetyWatch(self.planbook.mission.plan, self.events, self.controller.bindings)
        self.fleet.on_position = self.safety.on_position
        self.snapshot = Snapshot(
            drones=self.drones_json, coverage=lambda: self.coverage.json(time.time())
        )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _vertex_keys(self) -> list[tuple[int, int]]:
        return [(c.index, j) for c in self.planbook.mission.plan.cells for j in range(c.n)]

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> OcuService:
        if not self._recovered:  # a restart: a bound airframe that stays silent is lost
            self.fleet.expect(sorted(set(self.bindings().values())))
        self.hub.start()
        self._thread = threading.Thread(target=self._watch, name="ocu watch", daemon=True)
        self._thread.start()
        self.snapshot.start()
        self.events.emit("info", "start", "OCU started")
        warning = self.link_auth()["warning"]
        if warning is not None:
            self.events.emit("warning", "unsigned_link", warning)
        return self

    def stop(self) -> None:
        self.snapshot.stop()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self.controller.close()
        self.hub.close()
        self._save_signing_timestamp(force=True)
        self.db.close()

    def _watch(self) -> None:
        while not self._stop.wait(0.25):
            try:
                for af in self.fleet.sweep():
                    drone = self.controller.drone_of(af.sysid)
                    who = f"airframe {af.sysid}" + (
                        f" (drone {drone})" if drone is not None else ""
                    )
                    self.events.emit(
                        "alarm",
                        "lost",
                        f"{who} silent for {self.settings.lost_after_s:g} s: marked lost",
                        drone=drone,
                        sysid=af.sysid,
                    )
                    self.safety.gone(af.sysid, time.time())
                self.telemetry.tick()
                self.wind.tick()
                self.controller.tick()
                if not self._recovered:
                    self._check_recovered()
                self._save_signing_timestamp()
            except Exception:  # the watcher must survive anything
                log.exception("watch loop")

    def _check_recovered(self) -> None:
        """After a restart: once every bound drone is heard again (a position from its autopilot
        and a state from its agent), log how long it took, once."""
        states: dict[str, str] = {}
        for d, sysid in self.bindings().items():
            af = self.fleet.get(sysid)
            if af is None or af.lost or not af.position_time or af.agent.state == "unknown":
                return
            states[str(d)] = af.agent.state
        self._recovered = True
        took = time.time() - self.started_at
        airborne = sum(1 for d in self.bindings() if self.controller.airborne(d))
        self.events.emit(
            "info",
            "recovered",
            f"fleet recovered {took:.1f} s after the restart: {len(states)} drones heard, "
            f"{airborne} in the air",
            data={"seconds": round(took, 3), "states": states},
        )

    def _save_signing_timestamp(self, *, force: bool = False) -> None:
        """Persist the outgoing signing timestamp (every 5 s, and at stop) so a restart never
        signs with a timestamp the vehicles have already seen."""
        if self._signing is None:
            return
        now = time.monotonic()
        if force or now - self._signing_saved > 5.0:
            self._signing_saved = now
            stamp = max(ep.signing_timestamp for ep in self.hub.endpoints)
            self.db.set_meta("signing_timestamp", str(stamp))

    # -- queries -----------------------------------------------------------------------------
    def health(self) -> dict[str, Any]:
        report = self.planbook.mission.report
        return {
            "status": "ok",
            "uptime_s": time.time() - self.started_at,
            "plan_id": self.planbook.plan_id,
            "plan_ok": report.ok,
            "min_clearance_m": report.min_m,
            "airframes": len(self.fleet.airframes),
            "links": [ep.url for ep in self.hub.endpoints],
            "messages": self.fleet.messages,
            "telemetry_hz": self.telemetry.json(),
            "link": self.link_auth(),
        }

    def link_auth(self) -> dict[str, Any]:
        """Is every MAVLink link signed; if not, the warning the operator must see."""
        unsigned = [ep.url for ep in self.hub.endpoints if not ep.signed]
        return {
            "signed": not unsigned,
            "warning": (
                f"MAVLink link {', '.join(unsigned)} is unauthenticated (no signing key): anyone "
                "who reaches it can command the drones and forge their positions, so alarms "
                "and figures here may be false; set [service] signing_key_file"
            )
            if unsigned
            else None,
        }

    def _initial_bindings(self) -> dict[int, int]:
        """drone (global index) -> sysid: stored bindings, else the configured or default."""
        stored = {b.drone: b.sysid for b in self.db.bindings()}
        drones = self.planbook.mission.plan.drones
        return {g: stored.get(g, self.settings.airframes.get(g, g + 1)) for g in range(drones)}

    def bindings(self) -> dict[int, int]:
        return self.controller.bindings()

    # -- agent callbacks ---------------------------------------------------------------------
    def _reached(self, af: Airframe, seq: int, now: float) -> None:
        drone = self.controller.drone_of(af.sysid)
        plan = self.planbook.mission.plan
        if drone is None or seq < 1:
            return
        k0 = seq - 1
        total = sum(c.n for c in plan.cells)
        if k0 >= 2 * total:
            return  # a pad
        v, level = k0 // 2, 1 + k0 % 2
        for c in plan.cells:
            if v < c.n:
                self.coverage.visit(cell=c.index, vertex=v, level=level, drone=drone, at=now)
                return
            v -= c.n

    def _said(self, af: Airframe, severity: int, text: str) -> None:
        level = "info" if severity >= 5 else ("warning" if severity >= 3 else "alarm")
        self.events.emit(
            level, "agent", text, drone=self.controller.drone_of(af.sysid), sysid=af.sysid
        )

    def drones_json(self) -> dict[str, Any]:
        plan = self.planbook.mission.plan
        binds = self.bindings()
        by_id = []
        for g in range(plan.drones):
            cell, swarm_id = plan.cell_of(g)
            sysid = binds[g]
            af = self.fleet.get(sysid)
            by_id.append(
                {
                    "drone": g,
                    "cell": cell.index,
                    "swarm_id": swarm_id,
                    "sysid": sysid,
                    "airframe": af.json() if af else None,
                }
            )
        bound = set(binds.values())
        spares = [af.sysid for af in list(self.fleet.airframes.values()) if af.sysid not in bound]
        return {
            "at": time.time(),
            "drones": by_id,
            "airframes": self.fleet.snapshot(),
            "spares": sorted(spares),
            "safety": self.safety.json(),
            "link": self.link_auth(),
        }

    def flying(self) -> list[int]:
        """Drones armed, launching or airborne — lost ones count by their last known state."""
        out = []
        for d, sysid in self.bindings().items():
            af = self.fleet.get(sysid)
            if af is not None and (af.armed or self.controller.airborne(d)):
                out.append(d)
        return out

    # -- plan changes ------------------------------------------------------------------------
    def move_vertex(self, *, cell: int, vertex: int, lat: float, lon: float) -> EditVerdict:
        """The edit check; an accepted edit is pushed to every drone (adopted at a leg end)."""
        verdict = self.planbook.move_vertex(cell=cell, vertex=vertex, lat=lat, lon=lon)
        if verdict.accepted:
            self.safety.replan(self.planbook.mission.plan)
            threading.Thread(
                target=self.controller.agents.push_table_to_all, name="ocu push", daemon=True
            ).start()
        return verdict

    def new_plan(self, config: MissionConfig) -> None:
        flying = self.flying()
        if flying:
            raise PlanConflict(
                f"drones {flying} are flying (or were when last heard): a new "
                "plan can only be made while nothing flies (STOP them first)"
            )
        self.planbook.replace_plan(config)
        self.safety.replan(self.planbook.mission.plan)
        self.wind.configure(limit_mps=config.wind_limit_mps, action=config.wind_action)
        self.db.clear_bindings()
        self.controller.reset(self._initial_bindings())
        self.coverage = Coverage(
            self.db, self._vertex_keys(), time_scale=self.settings.time_scale, since=time.time()
        )
        self.snapshot.refresh()  # no read may see the old plan's drones
