"""The onboard agent: one MAVLink component (compid 191) that flies its drone's cycle.

:class:`Agent` owns the link and a single-threaded loop: it learns its system id from the
autopilot's HEARTBEAT, serves the parameter, mission and command protocols to the OCU,
feeds telemetry to the :class:`~firmware_rules._flight.Flight` state machine, and reports its
state at 1 Hz. It needs no ground link to fly: once launched, every decision is local.

Use :meth:`Agent.run` (blocking, as the CLI does) or :meth:`Agent.start` (a thread), and
:meth:`Agent.close`. :meth:`Agent.status` and :meth:`Agent.events` are safe from any thread.

Wire contract with the OCU (MAVLink 2; the OCU reaches (sysid, 191) through the vehicle):

- **Identity.** System id = the airframe's (from the autopilot's HEARTBEAT, or ``--sysid``),
  component 191. Until the sysid is known the agent sends only its HEARTBEAT, as system 0.
- **Parameters** (PARAM protocol, REAL32; :mod:`firmware_rules._params`): SWARM_ID, SWARM_K,
  SWARM_N, SWARM_VBASE, SWARM_VTOTAL, SWARM_DBASE (layout: locked while launched),
  SWARM_RESERVE, SWARM_RND_MARG, SWARM_RTN_FAC, SWARM_ACC_RAD, SWARM_BATT_MAH, SWARM_BATT_WH.
- **Waypoint table** (mission protocol, MAV_MISSION_TYPE_MISSION to component 191;
  :mod:`firmware_rules._mission_server`, layout in :mod:`firmware_rules._table`): seq 0 home,
  ``1 + 2(b + j)`` j^1, ``2 + 2(b + j)`` j^2, ``1 + 2V + g`` pad of drone g; read back with
  MISSION_REQUEST_LIST, checksum ``TABLE_CRC`` in the report.
- **Commands** (COMMAND_LONG / COMMAND_INT to component 191, one COMMAND_ACK each;
  :mod:`firmware_rules._commands`): MISSION_START launch, DO_LAND_START stop,
  NAV_RETURN_TO_LAUNCH return now, NAV_LAND land now, REQUEST_MESSAGE(0 or 42) report now.
- **State report** (:mod:`firmware_rules._report`): HEARTBEAT (custom_mode = AgentState),
  MISSION_CURRENT (seq = target), NAMED_VALUE_INT SWARM_ID / LEG_FROM / LEG_TO / LEG_RULE /
  ROUNDS / TABLE_CRC / TABLE_NEW / STOP_PEND, NAMED_VALUE_FLOAT E_LEFT / E_ROUND / E_BACK /
  E_NEED, at 1 Hz and on every state change and new leg; MISSION_ITEM_REACHED and STATUSTEXT
  as they happen.
- **Signing** (MAVLink 2, with ``signing_key`` / ``--signing-key FILE``;
  :mod:`firmware_rules._signing`): the key the vehicles and the OCU share (a file of 64 hex
  digits is the key, anything else a passphrase whose SHA-256 is the key). Everything the agent
  sends is signed, link id 0, timestamp from the wall clock (10 µs units since 2015-01-01, never
  going backwards). Only correctly signed input counts, from the autopilot as from the OCU:
  unsigned, forged, replayed and unknown-id frames are dropped unanswered, so an unsigned
  PARAM_SET, mission upload or command changes nothing. The number dropped is
  :attr:`Link.refused <firmware_rules._link.Link.refused>`, logged as a ``refused`` event
  (``count``) at most once a second while it grows. Without a key nothing is signed or checked.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import _commands as commands
from firmware_rules._autopilot import AUTOPILOT_COMPID, Autopilot
from firmware_rules._flight import Flight
from firmware_rules._link import COMPID, Link
from firmware_rules._mission_server import MissionServer
from firmware_rules._params import Params, ParamServer
from firmware_rules._report import Reporter, Status, heartbeat, statustext
from firmware_rules._state import AgentState
from firmware_rules._table import Table

M = mavlink
log = logging.getLogger("firmware_rules.agent")
TICK_S = 0.01
NOT_AUTOPILOTS = frozenset({M.MAV_AUTOPILOT_INVALID})
NOT_VEHICLES = frozenset({M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER})


class Agent:
    """The onboard agent of one drone.

    - ``autopilot``: pymavlink connection string to the flight controller
    - ``params``: initial parameter values (see :mod:`firmware_rules._params`);
      ``swarm_id`` is a shorthand for ``SWARM_ID``
    - ``sysid``: the vehicle's system id; ``None`` learns it from the autopilot's HEARTBEAT
    - ``log_path``: append every flight event as one JSON line (the onboard flight log)
    - ``report_hz``: state report rate (wall clock)
    - ``signing_key``: 32-byte MAVLink 2 signing key (None: an unsigned link)
    """

    def __init__(
        self,
        *,
        autopilot: str,
        swarm_id: int | None = None,
        params: Mapping[str, float] | None = None,
        sysid: int | None = None,
        log_path: str | Path | None = None,
        baud: int = 57600,
        report_hz: float = 1.0,
        signing_key: bytes | None = None,
    ) -> None:
        initial = dict(params or {})
        if swarm_id is not None:
            initial["SWARM_ID"] = swarm_id
        self._boot = time.monotonic()
        self.params = Params(initial)
        self.link = Link(autopilot, baud=baud, sysid=sysid or 0, signing_key=signing_key)
        self.sysid: int | None = sysid
        self.ap = Autopilot(self._send, sysid or 0, boot=self._boot)
        self._events: list[dict[str, Any]] = []
        self._log_file: IO[str] | None = open(log_path, "a") if log_path else None  # noqa: SIM115
        self.flight = Flight(
            ap=self.ap, params=self.params, emit=self._emit, notify=self.notify,
            reached=self._reached,
        )  # fmt: skip
        self.param_server = ParamServer(
            self.params, send=self._send, notify=self.notify, flying=self._flying
        )
        self.missions = MissionServer(
            send=self._send, on_table=self._on_table, check_table=self._check_table,
            may_clear=lambda: self.flight.state.on_ground, notify=self.notify,
        )  # fmt: skip
        self._actions: dict[int, commands.Action] = {
            commands.LAUNCH: self.flight.launch,
            commands.STOP: self.flight.stop,
            commands.RETURN_NOW: self.flight.return_now,
            commands.LAND_NOW: self.flight.land_now,
        }
        self._period = 1.0 / report_hz
        self._next_report = 0.0
        self._report_now = False
        self._reporter = Reporter()
        self._texts = 0  #: STATUSTEXTs sent: the id of a text sent in chunks
        self._refused, self._refused_noted = 0, 0.0
        self._lock = threading.Lock()
        #: a plain flag, not an Event: a signal handler sets it (request_stop), and an Event's
        #: lock taken again by a second signal inside the first handler deadlocks (sitl did)
        self._stopping = False
        self._thread: threading.Thread | None = None

    # ---------------------------------------------------------------------- lifecycle
    def start(self) -> Agent:
        if self._thread is None:
            self._thread = threading.Thread(target=self.run, name="agent", daemon=True)
            self._thread.start()
        return self

    def run(self) -> None:
        """Run until :meth:`close` (or :meth:`request_stop`) is called."""
        try:
            while not self._stopping:
                msgs = self.link.poll(TICK_S)
                with self._lock:
                    now = time.monotonic()
                    for msg in msgs:
                        self._dispatch(msg, now)
                    self._tick(now)
        finally:
            self.link.close()
            if self._log_file is not None:
                self._log_file.close()
                self._log_file = None

    def request_stop(self) -> None:
        """End :meth:`run` within a tick: from any thread or a signal handler (no lock)."""
        self._stopping = True

    def close(self) -> None:
        self._stopping = True
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def __enter__(self) -> Agent:
        return self.start()

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # ---------------------------------------------------------------------------- views
    def status(self) -> Status:
        with self._lock:
            return self._status()

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        with self._lock:
            return [dict(e) for e in self._events if kind is None or e["event"] == kind]

    def _status(self) -> Status:
        f = self.flight
        leg, est = f.leg, f.estimate
        table = f.table
        return Status(
            sysid=self.sysid, swarm_id=self.params.whole("SWARM_ID"), state=f.state,
            leg_from=leg.from_seq if leg else -1, leg_to=leg.to_seq if leg else -1,
            leg_rule=leg.rule if leg else 0, leg_kind=leg.kind if leg else "",
            rounds=f.rounds, table_items=len(table) if table else 0,
            table_crc=table.crc if table else 0, table_pending=f.pending is not None,
            stop_pending=f.stop_pending, energy_left=f.have(),
            round_cost=est.round if est else None, back_cost=est.back if est else None,
            need=est.need if est else None, reason=f.reason,
        )  # fmt: skip

    # ---------------------------------------------------------------------------- input
    def _dispatch(self, msg: mavlink.MAVLink_message, now: float) -> None:
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if self.sysid is None and not self._learn(msg):
            return
        if src_sys == self.sysid and src_comp == AUTOPILOT_COMPID:
            if msg.get_type() != "COMMAND_ACK" or getattr(msg, "target_component", 0) in (
                0,
                COMPID,
            ):
                self.ap.handle(msg, now)
            return
        if src_sys == self.sysid and src_comp == COMPID:
            return  # our own echo
        tsys = getattr(msg, "target_system", None)
        tcomp = getattr(msg, "target_component", None)
        if tsys is None or tcomp is None or tsys not in (0, self.sysid):
            return
        kind = msg.get_type()
        if kind.startswith("PARAM_"):
            if tcomp in (0, COMPID):
                self.param_server.handle(msg)
            return
        if tcomp != COMPID:
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, now)
        else:
            self.missions.handle(msg, now)

    def _learn(self, msg: mavlink.MAVLink_message) -> bool:
        if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != AUTOPILOT_COMPID:
            return False
        if msg.autopilot in NOT_AUTOPILOTS or msg.type in NOT_VEHICLES:
            return False
        self.sysid = msg.get_srcSystem()
        self.link.sysid = self.sysid
        self.ap.sysid = self.sysid
        log.info("autopilot is system %d", self.sysid)
        self._emit("sysid", sysid=self.sysid)
        return True

    def _command(self, msg: mavlink.MAVLink_message, now: float) -> None:
        result, reason = commands.dispatch(
            int(msg.command), float(msg.param1), now, self._actions,
            lambda: self._send_report(whole=True),
        )  # fmt: skip
        self._send(commands.ack(msg, result))
        self._emit("command", command=int(msg.command), result=result, reason=reason)
        if result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_UNSUPPORTED) and reason:
            self.notify(M.MAV_SEVERITY_WARNING, f"command {int(msg.command)} refused: {reason}")
        self._report_now = True

    # ---------------------------------------------------------------------------- timers
    def _tick(self, now: float) -> None:
        if self.sysid is not None:
            self.ap.keep_streams(now)
            self.missions.tick(now)
            self.flight.tick(now)
        if self._report_now or now >= self._next_report:
            self._report_now = False
            self._next_report = now + self._period
            self._send_report()
        if now >= self._refused_noted + 1.0:
            self._note_refused(now)

    def _note_refused(self, now: float) -> None:
        refused = self.link.refused
        if refused > self._refused:
            if not self._refused:
                log.warning("dropping MAVLink frames that are not correctly signed")
            self._refused, self._refused_noted = refused, now
            self._emit("refused", count=refused)

    def _send_report(self, *, whole: bool = False) -> None:
        """The report's changes (``whole``: every message), see :mod:`firmware_rules._report`."""
        status = self._status()
        if self.sysid is None:
            self._send(heartbeat(status))  # as system 0: opens UDP links, poisons no route
            return
        now = time.monotonic()
        boot_ms = int((now - self._boot) * 1000) & 0xFFFFFFFF
        for m in self._reporter.report(status, boot_ms, now, whole=whole):
            self._send(m)

    # --------------------------------------------------------------------------- output
    def _send(self, msg: mavlink.MAVLink_message) -> None:
        self.link.send(msg)

    def notify(self, severity: int, text: str) -> None:
        log.log(logging.WARNING if severity <= M.MAV_SEVERITY_WARNING else logging.INFO, text)
        self._texts += 1
        for m in statustext(severity, self.params.whole("SWARM_ID"), text, self._texts):
            self._send(m)
        self._emit("statustext", severity=severity, text=text)

    def _reached(self, seq: int) -> None:
        self._send(M.MAVLink_mission_item_reached_message(seq))

    def _emit(self, event: str, **fields: Any) -> None:
        record = {"t": time.time(), "event": event, **fields}
        if event in ("state", "leg"):  # a new leg at once: the OCU judges the corridor by it
            self._report_now = True
        self._events.append(record)
        if self._log_file is not None:
            self._log_file.write(json.dumps(record) + "\n")
            self._log_file.flush()

    # ------------------------------------------------------------------------ callbacks
    def _flying(self) -> bool:
        return not self.flight.state.on_ground

    def _on_table(self, table: Table | None) -> None:
        self.flight.offer_table(table, time.monotonic())

    def _check_table(self, table: Table) -> tuple[int, str] | None:
        layout = self.flight.layout if self._flying() else self.flight.layout_from_params()
        if layout is None or layout.problem() is not None:
            return None  # layout not set yet: checked again at launch
        problem = layout.table_problem(table)
        return None if problem is None else (int(M.MAV_MISSION_INVALID), problem)


def state_name(value: int) -> str:
    """Name of a HEARTBEAT custom_mode of the agent."""
    try:
        return AgentState(value).label
    except ValueError:
        return f"unknown({value})"
