"""Drones on an in-memory link (``memory:`` endpoint): no socket, no process.

Each :class:`MemoryDrone` is an autopilot (compid 1: HEARTBEAT, a 3-D fix, its position, the
stand-in's parameter table, ArduCopter's failsafe defaults included, answering
PARAM_REQUEST_READ and PARAM_SET as ArduCopter does, and the stand-in's mission server, so it
takes and reads back a fence as ArduCopter does) and
an onboard agent (compid 191) built from the agent's real mission server
(``firmware_rules._mission_server``): it takes parameters (echoing PARAM_VALUE), answers
commands with COMMAND_ACK (the result chosen per command) and serves the waypoint table. The
OCU's endpoint hands what it sends to :class:`MemoryAir`, which gives every frame to every
drone; each drone keeps only what is addressed to it and answers through the endpoint.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentState, Table
from firmware_rules._mission_server import MissionServer
from ocu.link.endpoint import Endpoint
from sitl._mission import FENCE
from sitl._mission import MissionServer as AutopilotMissions
from sitl._mission_items import MissionItem
from sitl._params import Params, default_specs

M = mavlink
AGENT = M.MAV_COMP_ID_ONBOARD_COMPUTER
AUTOPILOT = M.MAV_COMP_ID_AUTOPILOT1
#: the agent state a command moves the drone into (as the real agent reports it)
NEXT_STATE = {
    M.MAV_CMD_MISSION_START: AgentState.WAITING_GPS,
    M.MAV_CMD_NAV_LAND: AgentState.LANDING,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: AgentState.RETURNING,
    M.MAV_CMD_DO_LAND_START: AgentState.FLYING,
}


@dataclass
class MemoryDrone:
    sysid: int
    lat: float
    lon: float
    endpoint: Endpoint
    state: AgentState = AgentState.IDLE
    results: dict[int, int] = field(default_factory=dict)  #: command -> MAV_RESULT (default OK)
    params: dict[str, float] = field(default_factory=dict)
    commands: list[int] = field(default_factory=list)
    table: Table | None = None
    params_silent: bool = False  #: the autopilot answers no parameter request (a busy link)

    def __post_init__(self) -> None:
        self.autopilot_params = Params(default_specs(), lambda _name, _value: None)
        self._agent = M.MAVLink(None, srcSystem=self.sysid, srcComponent=AGENT)
        self._autopilot = M.MAVLink(None, srcSystem=self.sysid, srcComponent=AUTOPILOT)
        self._parser = M.MAVLink(None)
        self._parser.robust_parsing = True
        self.inbox: queue.Queue[bytes] = queue.Queue()
        self.server = MissionServer(
            send=self._send, on_table=self._on_table, check_table=lambda t: None,
            may_clear=lambda: self.state.on_ground, notify=lambda sev, text: None,
        )  # fmt: skip
        self.missions = AutopilotMissions(
            reply=lambda msg, _ch: self._send(msg, autopilot=True), clock=time.monotonic,
            home_item=lambda: MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT),
            current_seq=lambda: 0, on_change=lambda _mt: None, running=lambda: False,
        )  # fmt: skip
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"memory drone {self.sysid}")

    def start(self) -> MemoryDrone:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def fence(self) -> list[MissionItem]:
        """The fence its autopilot holds."""
        return self.missions.items(FENCE)

    def _on_table(self, table: Table | None) -> None:
        self.table = table

    def _send(self, msg: mavlink.MAVLink_message, *, autopilot: bool = False) -> None:
        self.endpoint.receive(bytes(msg.pack(self._autopilot if autopilot else self._agent)))

    def _report(self) -> None:
        """The autopilot's HEARTBEAT, fix and position, and the agent's HEARTBEAT."""
        armed = M.MAV_MODE_FLAG_SAFETY_ARMED if not self.state.on_ground else 0
        self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                   armed, 4, M.MAV_STATE_ACTIVE, 3), autopilot=True)  # fmt: skip
        lat, lon = round(self.lat * 1e7), round(self.lon * 1e7)
        self._send(M.MAVLink_gps_raw_int_message(0, 3, lat, lon, 0, 80, 80, 0, 0, 12),
                   autopilot=True)  # fmt: skip
        self._send(M.MAVLink_global_position_int_message(0, lat, lon, 0, 0, 0, 0, 0, 65535),
                   autopilot=True)  # fmt: skip
        self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                   M.MAV_AUTOPILOT_INVALID, 0, int(self.state), M.MAV_STATE_ACTIVE, 3))  # fmt: skip
        self._send(M.MAVLink_named_value_int_message(
            0, b"SWARM_ID", int(self.params.get("SWARM_ID", -1))
        ))  # fmt: skip

    def _run(self) -> None:
        last = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last >= 0.2:
                last = now
                self._report()
            try:
                data = self.inbox.get(timeout=0.02)
            except queue.Empty:
                self.server.tick(time.monotonic())
                continue
            for msg in self._parser.parse_buffer(data) or []:
                self._handle(msg)
            self.server.tick(time.monotonic())

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        if getattr(msg, "target_system", None) != self.sysid:
            return
        kind = msg.get_type()
        if getattr(msg, "target_component", None) == AUTOPILOT:
            if self.params_silent:
                return
            p, name = self.autopilot_params, str(getattr(msg, "param_id", "")).split("\x00")[0]
            i = None
            if kind.startswith("MISSION_"):
                self.missions.handle(msg, None)
                return
            if kind == "PARAM_REQUEST_READ":
                i = p.lookup(name, msg.param_index)
            elif kind == "PARAM_SET":
                i = p.set(name, float(msg.param_value))
            if i is not None:
                self._send(p.message(i), autopilot=True)
            return
        if getattr(msg, "target_component", None) != AGENT:
            return
        if kind == "PARAM_SET":
            name = msg.param_id.split("\x00", 1)[0]
            self.params[name] = float(msg.param_value)
            self._send(M.MAVLink_param_value_message(name.encode(), msg.param_value,
                       M.MAV_PARAM_TYPE_REAL32, len(self.params), 0))  # fmt: skip
        elif kind == "COMMAND_LONG":
            if msg.command != M.MAV_CMD_REQUEST_MESSAGE:  # (a request for its report: no act)
                self.commands.append(int(msg.command))
            result = self.results.get(int(msg.command), M.MAV_RESULT_ACCEPTED)
            if result == M.MAV_RESULT_ACCEPTED and msg.command in NEXT_STATE:
                self.state = NEXT_STATE[msg.command]
            self._send(M.MAVLink_command_ack_message(msg.command, result, 0, 0,
                       msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip
            self._report()
        else:
            self.server.handle(msg, time.monotonic())


class MemoryAir:
    """The air between the OCU's ``memory:`` endpoint and its drones: every frame the OCU
    sends reaches every drone (each keeps what is addressed to it)."""

    def __init__(self, endpoint: Endpoint) -> None:
        self.endpoint = endpoint
        self.drones: dict[int, MemoryDrone] = {}
        endpoint.attach(self._deliver)

    def add(self, sysid: int, lat: float, lon: float) -> MemoryDrone:
        drone = MemoryDrone(sysid, lat, lon, self.endpoint).start()
        self.drones[sysid] = drone
        return drone

    def _deliver(self, frame: bytes) -> None:
        for d in list(self.drones.values()):
            d.inbox.put(frame)

    def close(self) -> None:
        for d in self.drones.values():
            d.close()
