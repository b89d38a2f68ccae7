"""The OCU service: builds the parts, wires who hears what, runs the watch loop.

Every flow goes through the :mod:`bus <ocu.bus>`, wired in :meth:`OcuService._wire` and nowhere
else: a position goes endpoint -> hub -> fleet -> bus -> safety watch (-> event log ->
stream); an accepted vertex edit goes route -> plan book -> bus -> safety watch and table
pusher. Its background thread sweeps the fleet for lost airframes, keeps telemetry rates and
the wind watch, and runs the launch queue, the recharge policy and, after a restart, the
:mod:`recovery <ocu.service.recovery>` watch.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import (
    AgentSaid,
    AirframeLost,
    AutopilotSaid,
    Bus,
    LaunchFrom,
    PlanChanged,
    PositionHeard,
    Rebound,
    WaypointReached,
)
from ocu.config import MissionConfig
from ocu.errors import ConfigError, PlanConflict
from ocu.fleet.coverage import Coverage
from ocu.fleet.fleet import Fleet
from ocu.link.address import unreachable
from ocu.link.hub import LinkHub
from ocu.link.signing import Signing
from ocu.planning.endurance import advise_spares, rotation_json
from ocu.preflight.check import Preflight
from ocu.preflight.fence import Fences
from ocu.preflight.profile import safe_profile
from ocu.safety.envelope import load_envelope
from ocu.service.agents import AgentLink
from ocu.service.bindings import Bindings
from ocu.service.drones import Drones
from ocu.service.events import EventLog
from ocu.service.journal import Journal
from ocu.service.launch_queue import LaunchQueue
from ocu.service.launch_site import LaunchSite
from ocu.service.maintenance import Recharger, SitlRecharger
from ocu.service.operator import Operator
from ocu.service.planbook import PlanBook
from ocu.service.recharge import RechargePolicy
from ocu.service.recovery import Recovery
from ocu.service.safety import SafetyWatch
from ocu.service.snapshot import Snapshot
from ocu.service.telemetry import STATUS_STREAMS, STATUS_WANTS, TelemetryRates
from ocu.service.visits import Visits
from ocu.service.wind import WIND_INTERVAL_S, WindWatch
from ocu.settings import ServiceSettings
from ocu.store import Database

log = logging.getLogger("ocu.service")


class OcuService:
    def __init__(self, settings: ServiceSettings, mission: MissionConfig) -> None:
        self.settings = settings
        self.started_at = time.time()
        self.db = Database(settings.db_path)
        self.events = EventLog(self.db)
        self.bus = Bus()
        restart = bool(self.db.events(limit=1))  #: the log holds an earlier run
        envelope = load_envelope(settings.envelope) if settings.envelope else None
        self.planbook = PlanBook(self.db, self.events, mission, envelope, self.bus)
        plan = self.planbook.mission.plan
        self.bindings = Bindings(
            self.db, drones=plan.drones, configured=settings.airframes, bus=self.bus
        )
        problem = unreachable(self.bindings.as_dict(), settings.mavlink)
        if problem is not None:
            self.db.close()
            raise ConfigError(problem)
        self.fleet = Fleet(lost_after_s=settings.lost_after_s, bus=self.bus)
        self.fleet.mission_clock.scale = settings.time_scale  # (until the vehicles are heard)
        self.visits = Visits(
            self.db, plan, self.bindings, time_scale=settings.time_scale,
            mission=self.fleet.mission_clock.at,
        )  # fmt: skip
        key = settings.signing_key()
        stored = int(self.db.get_meta("signing_timestamp") or 0)  # +1 s: never reuse one
        self.signing = Signing(key, stored + 100_000 if stored else 0)
        self.hub = LinkHub(
            settings.mavlink, sysid=settings.gcs_sysid, tlog=settings.tlog,
            heartbeat_hz=settings.heartbeat_hz, signing=self.signing,
        )  # fmt: skip
        self.hub.add_listener(self.fleet.handle)
        self._signing_saved = 0.0
        # preparations can take seconds; emergency commands must never wait behind them
        self._prep_pool = ThreadPoolExecutor(max_workers=16, thread_name_prefix="ocu-prep")
        self._cmd_pool = ThreadPoolExecutor(max_workers=16, thread_name_prefix="ocu-cmd")
        self.drones = Drones(self.fleet, self.bindings)
        self.recovery = Recovery(
            restart=restart, started_at=self.started_at, fleet=self.fleet,
            bindings=self.bindings, drones=self.drones, events=self.events,
        )  # fmt: skip
        self.agents = AgentLink(
            hub=self.hub, fleet=self.fleet, planbook=self.planbook, db=self.db,
            events=self.events, bindings=self.bindings, pool=self._prep_pool,
        )  # fmt: skip
        self.site = LaunchSite(fleet=self.fleet, planbook=self.planbook)
        self.preflight = Preflight(
            hub=self.hub, fleet=self.fleet, events=self.events,
            rules=safe_profile(plan.config), mode=plan.config.preflight, plan=plan,
        )  # fmt: skip
        self.hub.add_listener(self.preflight.on_message)
        self.fences = Fences(hub=self.hub, plan=plan, db=self.db)
        self.queue = LaunchQueue(
            db=self.db, events=self.events, planbook=self.planbook, bindings=self.bindings,
            drones=self.drones, agents=self.agents, site=self.site, pool=self._prep_pool,
            time_scale=settings.time_scale, launch_hold=lambda: self.wind.held(),
            preflight=self.preflight, fences=self.fences, bus=self.bus,
        )  # fmt: skip
        recharger: Recharger = Recharger()
        if settings.recharger and settings.recharger.startswith("sitl:"):
            recharger = SitlRecharger(
                settings.recharger.removeprefix("sitl:"), charge_s=mission.airframe.charge_s,
                site=(mission.site.lat, mission.site.lon), drones=plan.drones,
            )  # fmt: skip
        self.recharge = RechargePolicy(
            queue=self.queue, bindings=self.bindings, planbook=self.planbook, db=self.db,
            events=self.events, site=self.site, recharger=recharger, pool=self._cmd_pool,
            persistent=settings.persistent, fleet=self.fleet, agents=self.agents,
        )  # fmt: skip
        self.queue.on_failed = self.recharge.on_launch_failed
        self._advice: tuple[Any, dict[str, Any]] | None = None  #: (plan id, the advice)
        self._advice_lock = threading.Lock()
        self._advising: Any = None  #: the plan id whose advice is being made
        self.operator = Operator(
            queue=self.queue, agents=self.agents, bindings=self.bindings, fleet=self.fleet,
            planbook=self.planbook, events=self.events, site=self.site,
            prep_pool=self._prep_pool, cmd_pool=self._cmd_pool,
        )  # fmt: skip
        cfg = plan.config
        self.wind = WindWatch(
            hub=self.hub, fleet=self.fleet, events=self.events, limit_mps=cfg.wind_limit_mps,
            action=cfg.wind_action, drone_of=self.bindings.drone_of,
            return_all=lambda: threading.Thread(
                target=self.operator.return_now, name="ocu wind return", daemon=True
            ).start(),
        )  # fmt: skip
        self.telemetry = TelemetryRates(
            hub=self.hub, fleet=self.fleet, streams=STATUS_STREAMS, wants=STATUS_WANTS,
            extra={mavlink.MAVLINK_MSG_ID_WIND: WIND_INTERVAL_S},
            time_scale=settings.time_scale, events=self.events,
        )  # fmt: skip
        self.safety = SafetyWatch(plan, self.events, self.bindings, time_scale=settings.time_scale)
        self.journal = Journal(self.events, self.bindings)
        self.snapshot = Snapshot(
            drones=self.drones_json, coverage=lambda: self.coverage.json(time.time())
        )
        self._wire()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _wire(self) -> None:
        """Who hears what (see :mod:`ocu.bus`); in order: each event reaches its subscribers
        in the order below, so a new plan rebinds the drones before the snapshot is remade."""
        on = self.bus.subscribe
        on(PositionHeard, self.safety.on_position)
        on(AirframeLost, self.safety.on_lost)
        on(LaunchFrom, self.safety.on_launch)
        on(AirframeLost, self.journal.on_lost)
        on(WaypointReached, self.visits.on_reached)
        on(WaypointReached, self.queue.phases.on_reached)
        on(AgentSaid, self.journal.on_said)
        on(AutopilotSaid, self.journal.on_autopilot)
        on(PlanChanged, self.safety.on_plan)
        on(PlanChanged, self.agents.on_plan)  # an edit: the new table to every drone
        on(PlanChanged, self.bindings.on_plan)  # a new plan: its drones bound first, then
        on(PlanChanged, self.queue.on_plan)  # ... launches, holds, STOP and epoch forgotten
        on(PlanChanged, self.queue.phases.on_plan)
        on(PlanChanged, self.recharge.on_plan)
        on(PlanChanged, self.wind.on_plan)
        on(PlanChanged, self.visits.on_plan)
        on(PlanChanged, self.preflight.on_plan)
        on(PlanChanged, self.fences.on_plan)
        on(PlanChanged, lambda _: self.snapshot.refresh())  # last: no read sees the old plan
        on(Rebound, lambda _: self.snapshot.refresh())  # nor the old binding

    @property
    def coverage(self) -> Coverage:
        return self.visits.coverage

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> OcuService:
        self.recovery.expect()
        self.queue.announce_origins()  # (a restart: a spare may be in transit from its site)
        self.hub.start()
        self._thread = threading.Thread(target=self._watch, name="ocu watch", daemon=True)
        self._thread.start()
        self.snapshot.start()
        self.events.emit("info", "start", "OCU started")
        warning = self.hub.auth()["warning"]
        if warning is not None:
            self.events.emit("warning", "unsigned_link", warning)
        return self

    def stop(self) -> None:
        self.snapshot.stop()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self.queue.closed = True  # a launch still running in the pool ends quietly
        self.agents.closed = True  # ... and a push after an edit
        self._prep_pool.shutdown(wait=False, cancel_futures=True)
        self._cmd_pool.shutdown(wait=False, cancel_futures=True)
        self.preflight.close()
        self.hub.close()
        self._save_signing_timestamp(force=True)
        self.db.close()

    def _watch(self) -> None:
        while not self._stop.wait(0.25):
            try:
                self.fleet.sweep()  # publishes the newly lost
                self.telemetry.tick()
                self.preflight.tick()
                self.wind.tick()
                self.queue.tick()
                self.recharge.tick()
                self.recovery.check()
                self._save_signing_timestamp()
            except Exception:  # the watcher must survive anything
                log.exception("watch loop")

    def _save_signing_timestamp(self, *, force: bool = False) -> None:
        """Persist the outgoing signing timestamp (every 5 s, and at stop) so a restart never
        signs with a timestamp the vehicles have already seen."""
        if not self.signing.enabled:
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
            "status": "ok", "uptime_s": time.time() - self.started_at,
            "plan_id": self.planbook.plan_id, "plan_ok": report.ok,
            "min_clearance_m": report.min_m, "airframes": len(self.fleet.airframes),
            "links": [ep.url for ep in self.hub.endpoints], "messages": self.fleet.messages,
            "telemetry_hz": self.telemetry.json(), "link": self.hub.auth(),
            "telemetry_links": self.telemetry.links(),
        }  # fmt: skip

    def drones_json(self) -> dict[str, Any]:
        """Every drone of the plan with its airframe, the spares, the safety figures."""
        return self.drones.json(self.planbook.mission.plan) | {
            "safety": self.safety.json(), "link": self.hub.auth(),
            "rotation": self.recharge.json(self.queue.clock()),
        }  # fmt: skip

    def rotation_json(self) -> dict[str, Any]:
        """The rotation's forecast now, and the advice for this plan: made once per plan, in
        the background (a plan of many cells takes a while to fly for eight hours); until it is
        made, ``advice`` says ``{"computing": true}``."""
        plan_id = self.planbook.plan_id
        with self._advice_lock:
            made = self._advice[1] if self._advice and self._advice[0] == plan_id else None
            if made is None and self._advising != plan_id:
                self._advising = plan_id
                threading.Thread(
                    target=self._advise, args=(plan_id,), name="ocu advice", daemon=True
                ).start()
        spares = sum(1 for s in list(self.fleet.airframes) if self.bindings.drone_of(s) is None)
        return self.recharge.json(self.queue.clock()) | {
            "spares_heard": spares, "advice": made if made is not None else {"computing": True},
        }  # fmt: skip

    def _advise(self, plan_id: Any) -> None:
        try:
            advice = rotation_json(advise_spares(self.planbook.mission.plan))
        except Exception:
            log.exception("recharge advice")
            advice = {"error": "the advisor failed: see the log"}
        with self._advice_lock:
            self._advice = (plan_id, advice)

    # -- plan changes ------------------------------------------------------------------------
    def new_plan(self, config: MissionConfig) -> None:
        """A new plan, only while nothing flies; the rest follows from its PlanChanged."""
        flying = self.drones.flying()
        if flying:
            raise PlanConflict(
                f"drones {flying} are flying (or were when last heard): a new "
                "plan can only be made while nothing flies (STOP them first)"
            )
        problem = unreachable(self.bindings.first(config.drones), self.settings.mavlink)
        if problem is not None:
            raise ConfigError(problem)
        self.planbook.replace_plan(config)
