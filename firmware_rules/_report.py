"""The agent's state report: what it sends, from compid 191, so the OCU can show it.

Once a second (and at once on every state change), broadcast:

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


def report(s: Status, boot_ms: int) -> list[mavlink.MAVLink_message]:
    """The full 1 Hz report."""
    total = s.table_items - 1 if s.table_items > 0 else 0xFFFF
    cycling = s.state is AgentState.FLYING and s.leg_kind == "cycle"
    ints = {
        "SWARM_ID": s.swarm_id, "LEG_FROM": s.leg_from, "LEG_TO": s.leg_to,
        "LEG_RULE": s.leg_rule, "ROUNDS": s.rounds, "TABLE_CRC": _signed(s.table_crc),
        "TABLE_NEW": int(s.table_pending), "STOP_PEND": int(s.stop_pending),
    }  # fmt: skip
    floats = {
        "E_LEFT": s.energy_left,
        "E_ROUND": s.round_cost,
        "E_BACK": s.back_cost,
        "E_NEED": s.need,
    }
    out = [
        heartbeat(s),
        M.MAVLink_mission_current_message(max(s.leg_to, 0), total, _mission_state(s), int(cycling)),
    ]
    out += [M.MAVLink_named_value_int_message(boot_ms, k.encode(), v) for k, v in ints.items()]
    out += [
        M.MAVLink_named_value_float_message(boot_ms, k.encode(), _f(v)) for k, v in floats.items()
    ]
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
