"""The fleet: airframes by system id, updated from every MAVLink message the OCU receives.

The per-message work is one dict lookup and a few attribute stores: the telemetry ingest
benchmark runs through :meth:`Fleet.handle`. Each GLOBAL_POSITION_INT taken is published as
:class:`~ocu.bus.PositionHeard`, each airframe the sweep marks lost as
:class:`~ocu.bus.AirframeLost`, each autopilot STATUSTEXT as :class:`~ocu.bus.AutopilotSaid`.
Agent messages (compid 191) are decoded by :mod:`ocu.fleet.agent_link`, which publishes reached
waypoints and texts.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import AirframeLost, AutopilotSaid, Bus, PositionHeard
from ocu.fleet.agent_link import AgentDecoder
from ocu.fleet.airframe import COPTER_MODES, Airframe
from ocu.fleet.clock import MissionClock

AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1
AGENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
GCS_TYPES = {mavlink.MAV_TYPE_GCS}

Message = Any
AgentHandler = Callable[[Airframe, Message, float], None]


class Fleet:
    """Live state of every airframe heard on any link."""

    def __init__(
        self,
        *,
        lost_after_s: float,
        bus: Bus | None = None,
        agent_handler: AgentHandler | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        """``bus`` hears what the fleet publishes (None: nobody); ``agent_handler`` decodes
        agent messages (default: an :class:`AgentDecoder` publishing on the same bus)."""
        self.lost_after_s = lost_after_s
        self._clock = clock
        self._bus = bus if bus is not None else Bus()
        self._agent_handler = (
            agent_handler if agent_handler is not None else AgentDecoder(self._bus)
        )
        self.airframes: dict[int, Airframe] = {}
        #: mission time as the vehicles fly it (their time_boot_ms), for timing phases
        self.mission_clock = MissionClock()
        self._expected: dict[int, float] = {}  #: sysid -> since when, for airframes not yet heard
        self.lock = threading.Lock()
        self.messages = 0
        self._autopilot: dict[str, Callable[[Airframe, Message, float], None]] = {
            "HEARTBEAT": _heartbeat,
            "GLOBAL_POSITION_INT": _position,
            "GPS_RAW_INT": _gps,
            "SYS_STATUS": _sys_status,
            "BATTERY_STATUS": _battery,
            "EXTENDED_SYS_STATE": _extended,
            "WIND": _wind,
            "STATUSTEXT": self._said,
        }

    def handle(self, msg: Message, airframe: int | None = None) -> None:
        """Update from one received message (any system, any component); ``airframe`` is its
        sender's airframe id (:mod:`ocu.link.address`; None: its system id)."""
        self.messages += 1
        sysid = msg.get_srcSystem()
        if sysid == 0:
            return  # not a vehicle (an agent that has not yet learnt its system id)
        if airframe is not None:
            sysid = airframe
        af = self.airframes.get(sysid)
        now = self._clock()
        if af is None:
            if msg.get_type() != "HEARTBEAT" or msg.type in GCS_TYPES:
                return  # systems appear with a heartbeat; other ground stations are ignored
            with self.lock:
                af = self.airframes.setdefault(sysid, Airframe(sysid=sysid, first_seen=now))
        comp = msg.get_srcComponent()
        if comp == AGENT:
            if self._agent_handler is not None:
                self._agent_handler(af, msg, now)
            return
        if comp != AUTOPILOT:
            return
        fn = self._autopilot.get(msg.get_type())
        if fn is not None:
            af.last_seen = now
            af.seen[msg.get_msgId()] = now
            if fn is _position and (abs(msg.lat) > 900_000_000 or abs(msg.lon) > 1_800_000_000):
                return  # an impossible fix (beyond +-90 / +-180 degrees): keep the last good one
            fn(af, msg, now)
            if fn is _position:
                if msg.time_boot_ms > 0:
                    self.mission_clock.heard(sysid, msg.time_boot_ms / 1000.0, now)
                self._bus.publish(PositionHeard(af, now))

    def _said(self, af: Airframe, msg: Message, now: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        self._bus.publish(AutopilotSaid(af, int(msg.severity), text.rstrip("\x00"), now))

    def expect(self, sysids: list[int]) -> None:
        """Airframes that should be out there (bound to drones, from the database after a
        restart): one never heard within the timeout is reported lost like a silent one, so a
        drone that died while the OCU was down does not go unnoticed."""
        now = self._clock()
        for s in sysids:
            if s not in self.airframes:
                self._expected.setdefault(s, now)

    def awaits(self, sysid: int) -> bool:
        """Is ``sysid`` expected (bound before a restart) and not heard yet?"""
        return sysid in self._expected and sysid not in self.airframes

    def sweep(self) -> list[Airframe]:
        """Mark airframes silent for longer than the timeout as lost; publish and return the
        newly lost."""
        now = self._clock()
        newly = []
        for sysid, since in list(self._expected.items()):
            if sysid in self.airframes:
                del self._expected[sysid]
            elif now - since > self.lost_after_s:
                del self._expected[sysid]
                with self.lock:
                    if sysid in self.airframes:
                        continue  # heard just now: not lost after all
                    af = Airframe(sysid=sysid, first_seen=since, last_seen=since, lost=True)
                    self.airframes[sysid] = af
                newly.append(af)
        for af in list(self.airframes.values()):
            silent = now - max(af.last_seen, af.agent.last_seen) > self.lost_after_s
            if silent and not af.lost:
                af.lost = True
                newly.append(af)
            elif not silent and af.lost:
                af.lost = False
        for af in newly:
            self._bus.publish(AirframeLost(af, now, self.lost_after_s))
        return newly

    def get(self, sysid: int) -> Airframe | None:
        return self.airframes.get(sysid)

    def snapshot(self) -> list[dict[str, Any]]:
        return [af.json() for af in sorted(list(self.airframes.values()), key=lambda a: a.sysid)]


def _heartbeat(af: Airframe, m: Message, now: float) -> None:
    af.custom_mode = m.custom_mode
    af.mode = COPTER_MODES.get(m.custom_mode, f"MODE_{m.custom_mode}")
    af.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    af.system_status = m.system_status
    af.autopilot = m.autopilot


def _position(af: Airframe, m: Message, now: float) -> None:
    af.lat = m.lat * 1e-7
    af.lon = m.lon * 1e-7
    af.alt_rel_m = m.relative_alt * 1e-3
    af.heading_deg = None if m.hdg == 65535 else m.hdg * 0.01
    af.velocity_mps = (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01)
    af.position_time = now


def _gps(af: Airframe, m: Message, now: float) -> None:
    af.gps_fix = m.fix_type


def _sys_status(af: Airframe, m: Message, now: float) -> None:
    af.voltage_v = None if m.voltage_battery == 65535 else m.voltage_battery * 1e-3
    if m.battery_remaining >= 0:
        af.battery_pct = m.battery_remaining


def _battery(af: Airframe, m: Message, now: float) -> None:
    if m.energy_consumed >= 0:
        af.energy_used_j = m.energy_consumed * 100.0  # hJ
    if m.battery_remaining >= 0:
        af.battery_pct = m.battery_remaining


def _extended(af: Airframe, m: Message, now: float) -> None:
    af.landed_state = m.landed_state


def _wind(af: Airframe, m: Message, now: float) -> None:
    if math.isfinite(m.speed) and math.isfinite(m.direction) and m.speed >= 0:
        af.wind_mps, af.wind_from_deg, af.wind_time = float(m.speed), m.direction % 360.0, now
