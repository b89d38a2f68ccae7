"""The waypoint table as the agent holds it, and where its own waypoints sit in it.

The OCU pushes one table, identical for every drone, with the mission protocol. Its order is
the wire contract (the same as the OCU's ``waypoint_table``; this package does not import it):

====================  =====================================================================
mission seq           item (every item MAV_CMD_NAV_WAYPOINT)
====================  =====================================================================
0                     home: the maintenance site (any global frame; not flown)
1 + 2·(b + j)         vertex j of the drone's cell, low waypoint j^1 (altitude L)
2 + 2·(b + j)         vertex j of the drone's cell, high waypoint j^2 (altitude H)
1 + 2·V + g           pad of global drone g = d + i (pad altitude Z)
====================  =====================================================================

``b`` (SWARM_VBASE) is the number of vertices of the cells before the drone's cell, ``V``
(SWARM_VTOTAL, 0 = b + n) the vertices of all cells, ``d`` (SWARM_DBASE) the global index of the
cell's drone 0 and ``i`` (SWARM_ID) the swarm ID. Items 1.. are MAV_FRAME_GLOBAL_RELATIVE_ALT
(_INT): metres above the maintenance site.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._geo import Position
from firmware_rules._rules import check_swarm
from firmware_rules._waypoint import Level, Waypoint

RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 6})  # 6: *_RELATIVE_ALT_INT
HOME_FRAMES = frozenset({0, 3, 5, 6})  # GLOBAL, GLOBAL_RELATIVE_ALT and their _INT forms
MAX_ITEMS = 4096


@dataclass(frozen=True, slots=True)
class Item:
    """One table item as received (MISSION_ITEM_INT fields; x/y are degE7)."""

    seq: int
    frame: int
    command: int
    x: int
    y: int
    z: float
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    autocontinue: int = 1

    @property
    def position(self) -> Position:
        return Position(self.x * 1e-7, self.y * 1e-7, float(self.z))


def check_item(item: Item) -> int:
    """The MAV_MISSION_RESULT for storing ``item`` in the table."""
    if item.command != mavlink.MAV_CMD_NAV_WAYPOINT:
        return int(mavlink.MAV_MISSION_UNSUPPORTED)
    frames = HOME_FRAMES if item.seq == 0 else RELATIVE_FRAMES
    if item.frame not in frames:
        return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    if not -900_000_000 <= item.x <= 900_000_000 or (item.x == 0 and item.y == 0):
        return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return int(mavlink.MAV_MISSION_INVALID_PARAM6_Y)
    if not math.isfinite(item.z) or abs(item.z) > 100_000.0:
        return int(mavlink.MAV_MISSION_INVALID_PARAM7)
    return int(mavlink.MAV_MISSION_ACCEPTED)


def table_crc(items: tuple[Item, ...]) -> int:
    """CRC-32 of the items' seq, frame, command, x, y, z (little-endian packed); 0 if empty."""
    crc = 0
    for it in items:
        crc = zlib.crc32(
            struct.pack("<HBHiif", it.seq, it.frame, it.command, it.x, it.y, it.z), crc
        )
    return crc


@dataclass(frozen=True, slots=True)
class Table:
    """A complete, item-checked waypoint table."""

    items: tuple[Item, ...]

    @property
    def crc(self) -> int:
        return table_crc(self.items)

    def __len__(self) -> int:
        return len(self.items)

    def position(self, seq: int) -> Position:
        return self.items[seq].position


@dataclass(frozen=True, slots=True)
class Layout:
    """Which table items are this drone's: from its swarm ID, k, n and the cell offsets."""

    drone_id: int
    k: int
    n: int
    vbase: int = 0
    vtotal: int = 0  #: 0 = one cell: vbase + n
    dbase: int = 0

    @property
    def vertices(self) -> int:
        return self.vtotal if self.vtotal > 0 else self.vbase + self.n

    def low_seq(self, j: int) -> int:
        return 1 + 2 * (self.vbase + j)

    def high_seq(self, j: int) -> int:
        return 2 + 2 * (self.vbase + j)

    @property
    def pad_seq(self) -> int:
        return 1 + 2 * self.vertices + self.dbase + self.drone_id

    @property
    def min_count(self) -> int:
        """Items a table needs for this layout: up to the pad of the cell's last drone."""
        return 1 + 2 * self.vertices + self.dbase + self.k

    def seq(self, wp: Waypoint) -> int:
        """Table seq of a waypoint of H_{n+1} (the maintenance vertex is this drone's pad)."""
        if wp.level is Level.PAD:
            return self.pad_seq
        if wp.level is Level.LOW:
            return self.low_seq(wp.vertex)
        return self.high_seq(wp.vertex)

    def problem(self) -> str | None:
        """Why this layout cannot be flown, or None."""
        if self.k == 0 or self.n == 0:
            return "SWARM_K and SWARM_N are not set"
        try:
            check_swarm(self.k, self.n)
        except ValueError as exc:
            return str(exc)
        if not 0 <= self.drone_id < self.k:
            return f"SWARM_ID {self.drone_id} is outside 0..{self.k - 1}"
        if self.vtotal and self.vtotal < self.vbase + self.n:
            return f"SWARM_VTOTAL {self.vtotal} < SWARM_VBASE + SWARM_N = {self.vbase + self.n}"
        return None

    def table_problem(self, table: Table) -> str | None:
        """Why ``table`` does not fit this layout, or None."""
        if len(table) < self.min_count:
            return f"table has {len(table)} items, this layout needs at least {self.min_count}"
        for j in range(self.n):
            low, high = table.items[self.low_seq(j)], table.items[self.high_seq(j)]
            if not low.z < high.z:
                return (
                    f"vertex {j}: low waypoint (seq {low.seq}) is not below high (seq {high.seq})"
                )
        return None
