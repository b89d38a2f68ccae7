"""Decoding the onboard agent's state report (compid 191), as ``firmware_rules`` defines it.

HEARTBEAT custom_mode is the :class:`~firmware_rules.AgentState`; MISSION_CURRENT carries the
table seq of the leg's target; NAMED_VALUE_INT / _FLOAT carry the swarm ID, the leg, the table
CRC and the energy figures (fractions of capacity); MISSION_ITEM_REACHED marks a waypoint
reached (a coverage visit); STATUSTEXT goes to the event log (a text longer than 50 bytes
arrives in MAVLink 2 chunks: one ``id``, ``chunk_seq`` 0, 1, ..., the last one short).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from firmware_rules import STATUSTEXT_BYTES, AgentState
from ocu.bus import AgentSaid, Bus, WaypointReached
from ocu.fleet.airframe import Airframe

Message = Any
CHUNK_WAIT_S = 2.0  #: a chunked text still incomplete this long after its first chunk is shown

_INTS = {
    "SWARM_ID": "swarm_id",
    "LEG_FROM": "leg_from",
    "LEG_TO": "leg_to",
    "LEG_RULE": "leg_rule",
    "ROUNDS": "rounds",
    "TABLE_CRC": "table_crc",
    "TABLE_NEW": "table_pending",
    "STOP_PEND": "stop_pending",
}
_FLOATS = {
    "E_LEFT": "energy_left",
    "E_ROUND": "energy_round",
    "E_BACK": "energy_back",
    "E_NEED": "energy_need",
}


def _name(raw: object) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]


@dataclass
class _Chunks:
    ident: int
    severity: int
    since: float
    parts: list[str]


class AgentDecoder:
    """Updates :class:`Airframe.agent` from agent messages; publishes reached waypoints and
    texts on the bus."""

    def __init__(self, bus: Bus | None = None) -> None:
        self._bus = bus  #: hears WaypointReached and AgentSaid (None: decode only)
        #: sysid -> the text arriving in chunks
        self._chunks: dict[int, _Chunks] = {}
        #: sysid -> id of the last chunked text completed (its chunks heard again are dropped)
        self._done: dict[int, int] = {}

    def _text(self, af: Airframe, msg: Message, now: float) -> None:
        held = self._chunks.get(af.sysid)
        text = _name(msg.text)
        ident = int(getattr(msg, "id", 0) or 0)
        if ident == 0:
            self._say(af, int(msg.severity), text)
            return
        seq = int(getattr(msg, "chunk_seq", 0) or 0)
        if held is not None and held.ident == ident and seq < len(held.parts):
            return  # a chunk heard twice (two links to the same drone)
        if held is None and self._done.get(af.sysid) == ident:
            return  # a chunk of the text just completed, heard again on the other link
        if held is None or held.ident != ident or seq != len(held.parts):
            if held is not None:
                self._flush(af)
            held = _Chunks(ident, int(msg.severity), now, [] if seq == 0 else ["[...] "])
            self._chunks[af.sysid] = held
        held.parts.append(text)
        if len(text) < STATUSTEXT_BYTES:  # the agent sends ASCII: one byte per character
            self._chunks.pop(af.sysid, None)
            self._done[af.sysid] = ident
            self._say(af, held.severity, "".join(held.parts))

    def _flush(self, af: Airframe) -> None:
        held = self._chunks.pop(af.sysid, None)
        if held is not None and held.parts:
            self._say(af, held.severity, "".join(held.parts) + " [...]")

    def _say(self, af: Airframe, severity: int, text: str) -> None:
        if self._bus is not None:
            self._bus.publish(AgentSaid(af, severity, text))

    def __call__(self, af: Airframe, msg: Message, now: float) -> None:
        a = af.agent
        a.last_seen = now
        held = self._chunks.get(af.sysid)
        if held is not None and now - held.since > CHUNK_WAIT_S:
            self._flush(af)  # its last chunk never came (the agent's heartbeats do): say what did
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            a.state_code = int(msg.custom_mode)
            try:
                a.state = AgentState(a.state_code)
            except ValueError:
                a.state = None
        elif mtype == "NAMED_VALUE_INT":
            attr = _INTS.get(_name(msg.name))
            if attr is not None:
                value = int(msg.value)
                if attr == "swarm_id":
                    a.identified = now
                if attr in ("leg_from", "leg_to", "swarm_id") and value < 0:
                    setattr(a, attr, None)
                elif attr in ("table_pending", "stop_pending"):
                    setattr(a, attr, bool(value))
                else:
                    setattr(a, attr, value & 0xFFFFFFFF if attr == "table_crc" else value)
        elif mtype == "NAMED_VALUE_FLOAT":
            attr = _FLOATS.get(_name(msg.name))
            if attr is not None:
                fvalue = float(msg.value)
                setattr(a, attr, fvalue if math.isfinite(fvalue) else None)  # JSON has no inf
        elif mtype == "MISSION_ITEM_REACHED":
            if self._bus is not None:
                self._bus.publish(WaypointReached(af, int(msg.seq), now))
        elif mtype == "STATUSTEXT" and self._bus is not None:
            self._text(af, msg, now)
