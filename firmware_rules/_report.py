"""The agent's state report: what it sends, from compid 191, so the OCU can show it.

Once a second (and at once on every state change and new leg), broadcast the HEARTBEAT, and
with it each of the other messages below **that changed** since it was last sent (a float: by
:data:`FLOAT_STEP`, or at all after :data:`FLOAT_EVERY_S`); every message every
:data:`REFRESH_S` (a lost one heals, an OCU that restarts learns everything), and all at once on
MAV_CMD_REQUEST_MESSAGE (0 or 42). A telemetry radio carries a few kB/s: the whole report every
second is ~400 bytes a drone, the changes ~100 (:class:`Reporter`).

- ``HEARTBEAT``: type ``MAV_TYPE_ONBOARD_CONTROLLER``, autopilot ``MAV_AUTOPILOT_INVALID``,
  base_mode ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, **custom_mode = AgentState** (0 idle,
  1 waiting_gps, 2 arming, 3 taking_off, 4 flying, 5 returning, 6 landing, 7 landed,
  8 override, 9 aborted), system_status STANDBY on the ground, ACTIVE in the air, CRITICAL in
  override, BOOT before the autopilot's sysid is known.
- ``MISSION_CURRENT``: seq = table seq of the current leg's target (0: none), total = table
  items - 1 (0xFFFF: no table), mission_state ACTIVE in flight / NOT_STARTED / COMPLETE after a
  landing / NO_MISSION, mission_mode 1 while flying its cycle.
- ``NAMED_VALUE_INT``: ``SWARM_ID``, ``LEG_FROM`` / ``LEG_TO`` (table seqs of the current leg,
  -1 without one), ``LEG_RULE`` (rule 1-5 that chose it, 0 takeoff/emergency), ``ROUNDS``
  (rounds completed this flight), ``TABLE_CRC`` (CRC-32 of the table in force as a signed
  int32, see ``firmware_rules._table.table_crc``), ``TABLE_NEW`` (1: a newer accepted table
  waits for the next leg boundary), ``STOP_PEND`` (1: stop requested).
- ``NAMED_VALUE_FLOAT`` (fractions of capacity, NaN = unknown): ``E_LEFT`` (battery left),
  ``E_ROUND`` (cost of a round), ``E_BACK`` (cost of the way back and landing), ``E_NEED``
  (what continuing at i^1 needs: margin x round + back + reserve).

Events, sent when they happen: ``MISSION_ITEM_REACHED`` (seq of each table waypoint reached)
and ``STATUSTEXT`` (decisions, refusals, landings; text starts with ``swarm <ID>:``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._state import AgentState

M = mavlink


@dataclass(frozen=True, slots=True)
class Status:
    """A snapshot of the agent (what the report carries, plus a few local details)."""

    sysid: int | None
    swarm_id: int
    state: AgentState
    leg_from: int
    leg_to: int
    leg_rule: int
    leg_kind: str
    rounds: int
    table_items: int
    table_crc: int
    table_pending: bool
    stop_pending: bool
    energy_left: float | None
    round_cost: float | None
    back_cost: float | None
    need: float | None
    reason: str


def _signed(value: int) -> int:
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value >= 1 << 31 else value


def _f(value: float | None) -> float:
    return math.nan if value is None else float(value)


def _system_status(s: Status) -> int:
    if s.sysid is None:
        return int(M.MAV_STATE_BOOT)
    if s.state is AgentState.OVERRIDE:
        return int(M.MAV_STATE_CRITICAL)
    return int(M.MAV_STATE_ACTIVE if not s.state.on_ground else M.MAV_STATE_STANDBY)


def _mission_state(s: Status) -> int:
    if s.table_items == 0:
        return int(M.MISSION_STATE_NO_MISSION)
    if s.state is AgentState.LANDED:
        return int(M.MISSION_STATE_COMPLETE)
    if s.state.on_ground:
        return int(M.MISSION_STATE_NOT_STARTED)
    return int(M.MISSION_STATE_ACTIVE)


def heartbeat(s: Status) -> mavlink.MAVLink_message:
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(s.state), _system_status(s), 3,
    )  # fmt: skip


REFRESH_S = 10.0  #: every message of the report is sent at least this often
FLOAT_EVERY_S = 5.0  #: a float that moved at all is sent at most this late ...
FLOAT_STEP = 0.005  #: ... and at once when it moved this much (half a per cent of capacity)


def _values(s: Status) -> tuple[tuple[int, int, int, int], dict[str, int], dict[str, float]]:
    """MISSION_CURRENT's fields, the NAMED_VALUE_INTs and the NAMED_VALUE_FLOATs of ``s``."""
    total = s.table_items - 1 if s.table_items > 0 else 0xFFFF
    cycling = s.state is AgentState.FLYING and s.leg_kind == "cycle"
    current = (max(s.leg_to, 0), total, _mission_state(s), int(cycling))
    ints = {
        "SWARM_ID": s.swarm_id, "LEG_FROM": s.leg_from, "LEG_TO": s.leg_to,
        "LEG_RULE": s.leg_rule, "ROUNDS": s.rounds, "TABLE_CRC": _signed(s.table_crc),
        "TABLE_NEW": int(s.table_pending), "STOP_PEND": int(s.stop_pending),
    }  # fmt: skip
    floats = {
        "E_LEFT": _f(s.energy_left),
        "E_ROUND": _f(s.round_cost),
        "E_BACK": _f(s.back_cost),
        "E_NEED": _f(s.need),
    }
    return current, ints, floats


def report(s: Status, boot_ms: int) -> list[mavlink.MAVLink_message]:
    """The whole report: every message."""
    current, ints, floats = _values(s)
    out = [heartbeat(s), M.MAVLink_mission_current_message(*current)]
    out += [M.MAVLink_named_value_int_message(boot_ms, k.encode(), v) for k, v in ints.items()]
    out += [M.MAVLink_named_value_float_message(boot_ms, k.encode(), v) for k, v in floats.items()]
    return out


def _moved(old: float, new: float) -> bool:
    if math.isnan(old) or math.isnan(new):
        return math.isnan(old) != math.isnan(new)
    return old != new


class Reporter:
    """The report as changes (see the module docstring). ``now``: seconds, any monotonic
    clock (the agent's wall clock)."""

    def __init__(self) -> None:
        self._sent: dict[str, tuple[object, float]] = {}  #: message key -> (value, when)
        self._whole_at = -math.inf

    def report(
        self, s: Status, boot_ms: int, now: float, *, whole: bool = False
    ) -> list[mavlink.MAVLink_message]:
        whole = whole or now - self._whole_at >= REFRESH_S
        if whole:
            self._whole_at = now
        current, ints, floats = _values(s)
        out = [heartbeat(s)]
        sent = self._sent
        if whole or sent.get("MISSION_CURRENT", (None, 0.0))[0] != current:
            sent["MISSION_CURRENT"] = (current, now)
            out.append(M.MAVLink_mission_current_message(*current))
        for k, v in ints.items():
            if whole or k not in sent or sent[k][0] != v:
                sent[k] = (v, now)
                out.append(M.MAVLink_named_value_int_message(boot_ms, k.encode(), v))
        for k, f in floats.items():
            last = sent.get(k)
            due = whole or last is None
            if not due and last is not None:
                old = float(last[0])  # type: ignore[arg-type]
                moved = _moved(old, f)
                due = moved and (
                    math.isnan(old) or math.isnan(f) or abs(f - old) >= FLOAT_STEP
                    or now - last[1] >= FLOAT_EVERY_S
                )  # fmt: skip
            if due:
                sent[k] = (f, now)
                out.append(M.MAVLink_named_value_float_message(boot_ms, k.encode(), f))
        return out


#: STATUSTEXT carries 50 bytes; a longer text goes in chunks (MAVLink 2: one ``id``,
#: ``chunk_seq`` 0, 1, ...; the last chunk is shorter than 50 bytes, or empty)
TEXT_BYTES = 50
MAX_CHUNKS = 6


def statustext(
    severity: int, swarm_id: int, text: str, text_id: int = 0
) -> list[mavlink.MAVLink_message]:
    """``text`` as STATUSTEXT chunks, in printable ASCII (``?`` for anything else, so every
    byte is a character, no chunk ends inside one and no NUL ends a text early); ``text_id``:
    nonzero and new for every multi-chunk text; a text that fits is one message with id 0."""
    raw = f"swarm {swarm_id}: {text}".encode("ascii", "replace")
    body = bytes(b if 32 <= b < 127 else 63 for b in raw)
    limit = TEXT_BYTES * MAX_CHUNKS - 1
    if len(body) > limit:
        body = body[: limit - 3] + b"..."
    if len(body) <= TEXT_BYTES:
        return [M.MAVLink_statustext_message(severity, body, 0, 0)]
    chunks = [body[i : i + TEXT_BYTES] for i in range(0, len(body), TEXT_BYTES)]
    if len(chunks[-1]) == TEXT_BYTES:
        chunks.append(b"")  # a full last chunk would leave the receiver waiting for more
    ident = text_id & 0xFFFF or 1
    return [M.MAVLink_statustext_message(severity, c, ident, k) for k, c in enumerate(chunks)]
