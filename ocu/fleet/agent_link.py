"""Decoding the onboard agent's state report (compid 191), as ``firmware_rules`` defines it.

HEARTBEAT custom_mode is the :class:`~firmware_rules.AgentState`; MISSION_CURRENT carries the
table seq of the leg's target; NAMED_VALUE_INT / _FLOAT carry the swarm ID, the leg, the table
CRC and the energy figures (fractions of capacity); MISSION_ITEM_REACHED marks a waypoint
reached (a coverage visit); STATUSTEXT goes to the event log (a text longer than 50 bytes
arrives in MAVLink 2 chunks: one ``id``, ``chunk_seq`` 0, 1, ..., the last one short).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from firmware_rules import AgentState
from ocu.fleet.airframe import Airframe

Message = Any
Reached = Callable[[Airframe, int, float], None]  #: (airframe, table seq, time)
Said = Callable[[Airframe, int, str], None]  #: (airframe, severity, text)
TEXT_BYTES = 50  #: STATUSTEXT's text field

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


class AgentDecoder:
    """Updates :class:`Airframe.agent` from agent messages; calls back on reached waypoints."""

    def __init__(self, *, reached: Reached | None = None, said: Said | None = None) -> None:
        self._reached = reached
        self._said = said
        #: sysid -> (text id, chunks so far) of a text arriving in chunks
        self._chunks: dict[int, tuple[int, list[str]]] = {}

    def _text(self, af: Airframe, msg: Message) -> None:
        assert self._said is not None
        text = _name(msg.text)
        ident = int(getattr(msg, "id", 0) or 0)
        if ident == 0:
            self._said(af, int(msg.severity), text)
            return
        seq = int(getattr(msg, "chunk_seq", 0) or 0)
        held = self._chunks.get(af.sysid)
        if held is None or held[0] != ident or seq != len(held[1]):
            if held is not None and held[1]:  # a text cut off by a lost chunk: say what came
                self._said(af, int(msg.severity), "".join(held[1]) + " [...]")
            held = (ident, []) if seq == 0 else (ident, ["[...] "])
        held[1].append(text)
        if len(text.encode()) < TEXT_BYTES:
            self._chunks.pop(af.sysid, None)
            self._said(af, int(msg.severity), "".join(held[1]))
        else:
            self._chunks[af.sysid] = held

    def __call__(self, af: Airframe, msg: Message, now: float) -> None:
        a = af.agent
        a.last_seen = now
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            try:
                a.state = AgentState(msg.custom_mode).label
            except ValueError:
                a.state = f"state_{msg.custom_mode}"
        elif mtype == "NAMED_VALUE_INT":
            attr = _INTS.get(_name(msg.name))
            if attr is not None:
                value = int(msg.value)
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
            if self._reached is not None:
                self._reached(af, int(msg.seq), now)
        elif mtype == "STATUSTEXT" and self._said is not None:
            self._text(af, msg)
