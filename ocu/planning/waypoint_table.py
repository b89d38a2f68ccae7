"""The waypoint table: every waypoint of one cell in one fixed order, identical for every drone
of the cell (a plan of many cells gives each drone only its own cell's table: 2n + k + 1
items, not the whole swarm's).

This is what the OCU pushes to each drone's agent with the MAVLink mission protocol, so the
order is part of the wire contract:

====================  =====================================================================
mission seq           item
====================  =====================================================================
0                     home: the maintenance site at ground level (ArduPilot's seq 0)
1 + 2·j               vertex j of the cell, low waypoint j^1 (altitude L of the cell)
2 + 2·j               vertex j of the cell, high waypoint j^2 (altitude H of the cell)
1 + 2·n + i           pad of the cell's drone i (swarm ID), pad altitude Z
====================  =====================================================================

Altitudes are metres relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT). The agent's layout
(:class:`firmware_rules.Layout`) can also place a cell inside a larger table (``SWARM_VBASE``,
``SWARM_VTOTAL``, ``SWARM_DBASE``); the OCU sets them to 0, n and 0.

The seq arithmetic is written once, in :class:`firmware_rules.Layout` (the agent's side of the
contract): every seq here — building the table, the agent's SWARM_* parameters, decoding a
reached seq (:meth:`WaypointTable.where`), the safety monitor's routes — comes from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import Layout, table_crc
from firmware_rules import TableItem as AgentItem
from ocu.planning.plan import Plan

FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  #: every item's frame on the wire
NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT


@dataclass(frozen=True, slots=True)
class TableItem:
    seq: int
    lat: float
    lon: float
    alt: float  #: metres relative to home
    name: str  #: "home", "c0 3^1", "c0 3^2", "pad 2"


class Place(NamedTuple):
    """What a table seq is: a vertex waypoint (``level`` 1 low, 2 high) or a pad (``drone``)."""

    cell: int | None
    vertex: int | None
    level: int | None
    drone: int | None


def agent_layout(plan: Plan, drone: int) -> Layout:
    """Drone ``drone``'s (global index) view of its cell's table, as its agent computes it."""
    cell, swarm_id = plan.cell_of(drone)
    return Layout(swarm_id, cell.k, cell.n, vbase=0, vtotal=cell.n, dbase=0)


def agent_parameters(plan: Plan, drone: int) -> dict[str, int]:
    """The SWARM_* parameters that give drone ``drone``'s agent its identity and layout."""
    lay = agent_layout(plan, drone)
    return {
        "SWARM_ID": lay.drone_id, "SWARM_K": lay.k, "SWARM_N": lay.n, "SWARM_VBASE": lay.vbase,
        "SWARM_VTOTAL": lay.vertices, "SWARM_DBASE": lay.dbase,
    }  # fmt: skip


@dataclass(frozen=True, slots=True)
class WaypointTable:
    """One cell's table: what each of its drones holds."""

    items: tuple[TableItem, ...]
    layout: Layout  #: the layout of the cell's drone 0
    cell: int  #: the cell's index in the plan
    first_drone: int  #: global index of the cell's drone 0

    def __len__(self) -> int:
        return len(self.items)

    @property
    def vertices(self) -> int:
        """n, the cell's vertices."""
        return self.layout.vertices

    def low_seq(self, j: int) -> int:
        return self.layout.low_seq(j)

    def high_seq(self, j: int) -> int:
        return self.layout.high_seq(j)

    def pad_seq(self, drone: int) -> int:
        """Seq of the pad of drone ``drone`` (global index) of this cell."""
        if not 0 <= drone - self.first_drone < self.layout.k:
            raise ValueError(f"drone {drone} is not in cell {self.cell}")
        return self.layout.pad_seq + drone - self.first_drone

    def where(self, seq: int) -> Place | None:
        """The waypoint a seq stands for; None for home (0) and seqs past the table."""
        if not 0 < seq < len(self.items):
            return None
        first_pad = self.layout.pad_seq
        if seq >= first_pad:
            return Place(self.cell, None, None, self.first_drone + seq - first_pad)
        j, high = divmod(seq - self.layout.low_seq(0), 2)
        return Place(self.cell, j, 1 + high, None)

    @property
    def crc(self) -> int:
        """The CRC-32 the onboard agent reports for this table once it holds it (TABLE_CRC):
        over the items as they travel (MISSION_ITEM_INT, frame 6, lat/lon in 1e-7 degrees)."""
        return table_crc(
            tuple(
                AgentItem(it.seq, FRAME, NAV_WAYPOINT, round(it.lat * 1e7), round(it.lon * 1e7),
                          float(it.alt))
                for it in self.items
            )
        )  # fmt: skip


def waypoint_table(plan: Plan, cell: int = 0) -> WaypointTable:
    """The table of one cell of a plan (its drones get only their own cell's), every item at
    the seq its layout gives it."""
    c = plan.cells[cell]
    lay = agent_layout(plan, c.first_drone)
    slots: dict[int, TableItem] = {0: TableItem(0, plan.config.site.lat, plan.config.site.lon,
                                                0.0, "home")}  # fmt: skip
    ll = plan.frame.to_geodetic(np.column_stack([c.xy, np.zeros(c.n)]))
    for j in range(c.n):
        lat, lon = float(ll[j, 0]), float(ll[j, 1])
        low, high = lay.low_seq(j), lay.high_seq(j)
        slots[low] = TableItem(low, lat, lon, c.low, f"c{c.index} {j}^1")
        slots[high] = TableItem(high, lat, lon, c.high, f"c{c.index} {j}^2")
    pads = plan.frame.to_geodetic(plan.pads[c.first_drone : c.first_drone + c.k])
    for i in range(c.k):
        g = c.first_drone + i
        seq = agent_layout(plan, g).pad_seq
        slots[seq] = TableItem(seq, float(pads[i, 0]), float(pads[i, 1]),
                               float(plan.pads[g, 2]), f"pad {g}")  # fmt: skip
    if sorted(slots) != list(range(len(slots))):
        raise AssertionError("the layout leaves a gap in the waypoint table")  # a layout bug
    return WaypointTable(items=tuple(slots[i] for i in range(len(slots))), layout=lay,
                         cell=c.index, first_drone=c.first_drone)  # fmt: skip


def cell_tables(plan: Plan) -> tuple[WaypointTable, ...]:
    """Every cell's table, by cell index."""
    return tuple(waypoint_table(plan, c.index) for c in plan.cells)


def table_of(plan: Plan, drone: int) -> WaypointTable:
    """The table drone ``drone`` (global index) holds: its cell's."""
    return waypoint_table(plan, plan.cell_of(drone)[0].index)
