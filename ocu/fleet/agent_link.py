"""Decoding the onboard agent's state report (compid 191), as ``firmware_rules`` defines it.

HEARTBEAT custom_mode is the :class:`~firmware_rules.AgentState`; MISSION_CURRENT carries the
table seq of the leg's target; NAMED_VALUE_INT / _FLOAT carry the swarm ID, the leg, the table
CRC and the energy figures (fractions of capacity); MISSION_ITEM_REACHED marks a waypoint
reached (a coverage visit); STATUSTEXT goes to the event log.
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
            self._said(af, int(msg.severity), _name(msg.text))
