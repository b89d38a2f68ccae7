"""The waypoint table: every waypoint of the plan in one fixed order, identical for every drone.

This is what the OCU pushes to each drone's agent with the MAVLink mission protocol, so the
order is part of the wire contract:

====================  =====================================================================
mission seq           item
====================  =====================================================================
0                     home: the maintenance site at ground level (ArduPilot's seq 0)
1 + 2·(b + j)         vertex j of cell c, low waypoint j^1 (altitude L of the cell)
2 + 2·(b + j)         vertex j of cell c, high waypoint j^2 (altitude H of the cell)
1 + 2·V + g           pad of drone g (global index), pad altitude Z
====================  =====================================================================

where b is the number of vertices of the cells before c and V the number of vertices of all
cells. Altitudes are metres relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).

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
    """Drone ``drone``'s (global index) view of the table, as its agent computes it."""
    cell, swarm_id = plan.cell_of(drone)
    vbase = sum(c.n for c in plan.cells[: cell.index])
    vtotal = sum(c.n for c in plan.cells)
    return Layout(swarm_id, cell.k, cell.n, vbase=vbase, vtotal=vtotal, dbase=cell.first_drone)


def agent_parameters(plan: Plan, drone: int) -> dict[str, int]:
    """The SWARM_* parameters that give drone ``drone``'s agent its identity and layout."""
    lay = agent_layout(plan, drone)
    return {
        "SWARM_ID": lay.drone_id, "SWARM_K": lay.k, "SWARM_N": lay.n, "SWARM_VBASE": lay.vbase,
        "SWARM_VTOTAL": lay.vertices, "SWARM_DBASE": lay.dbase,
    }  # fmt: skip


@dataclass(frozen=True, slots=True)
class WaypointTable:
    items: tuple[TableItem, ...]
    layouts: tuple[Layout, ...]  #: per cell: the layout of its drone 0

    def __len__(self) -> int:
        return len(self.items)

    @property
    def vertices(self) -> int:
        """V, the vertices of all cells."""
        return self.layouts[0].vertices

    def low_seq(self, cell: int, j: int) -> int:
        return self.layouts[cell].low_seq(j)

    def high_seq(self, cell: int, j: int) -> int:
        return self.layouts[cell].high_seq(j)

    def pad_seq(self, drone: int) -> int:
        return self.layouts[0].pad_seq + drone  # drone 0 of cell 0 has global index 0

    def where(self, seq: int) -> Place | None:
        """The waypoint a seq stands for; None for home (0) and seqs past the table."""
        if not 0 < seq < len(self.items):
            return None
        first_pad = self.pad_seq(0)
        if seq >= first_pad:
            return Place(None, None, None, seq - first_pad)
        for c, lay in enumerate(self.layouts):
            if lay.low_seq(0) <= seq <= lay.high_seq(lay.n - 1):
                j, high = divmod(seq - lay.low_seq(0), 2)
                return Place(c, j, 1 + high, None)
        return None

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


def waypoint_table(plan: Plan) -> WaypointTable:
    """The table of a plan, every item at the seq its layout gives it."""
    layouts = tuple(agent_layout(plan, c.first_drone) for c in plan.cells)
    slots: dict[int, TableItem] = {0: TableItem(0, plan.config.site.lat, plan.config.site.lon,
                                                0.0, "home")}  # fmt: skip
    for c, lay in zip(plan.cells, layouts, strict=True):
        ll = plan.frame.to_geodetic(np.column_stack([c.xy, np.zeros(c.n)]))
        for j in range(c.n):
            lat, lon = float(ll[j, 0]), float(ll[j, 1])
            low, high = lay.low_seq(j), lay.high_seq(j)
            slots[low] = TableItem(low, lat, lon, c.low, f"c{c.index} {j}^1")
            slots[high] = TableItem(high, lat, lon, c.high, f"c{c.index} {j}^2")
    pads = plan.pads_geodetic()
    for g in range(plan.drones):
        seq = agent_layout(plan, g).pad_seq
        slots[seq] = TableItem(seq, float(pads[g, 0]), float(pads[g, 1]), float(plan.pads[g, 2]),
                               f"pad {g}")  # fmt: skip
    if sorted(slots) != list(range(len(slots))):
        raise AssertionError("the layout leaves a gap in the waypoint table")  # a layout bug
    return WaypointTable(items=tuple(slots[i] for i in range(len(slots))), layouts=layouts)
