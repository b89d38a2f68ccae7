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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import TableItem as AgentItem
from firmware_rules import table_crc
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


@dataclass(frozen=True, slots=True)
class WaypointTable:
    items: tuple[TableItem, ...]
    vertex_base: tuple[int, ...]  #: per cell, vertices of the cells before it
    vertices: int  #: V, vertices of all cells

    def __len__(self) -> int:
        return len(self.items)

    def low_seq(self, cell: int, j: int) -> int:
        return 1 + 2 * (self.vertex_base[cell] + j)

    def high_seq(self, cell: int, j: int) -> int:
        return 2 + 2 * (self.vertex_base[cell] + j)

    def pad_seq(self, drone: int) -> int:
        return 1 + 2 * self.vertices + drone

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
    """The table of a plan, in the documented order."""
    items = [TableItem(0, plan.config.site.lat, plan.config.site.lon, 0.0, "home")]
    bases = []
    base = 0
    for c in plan.cells:
        bases.append(base)
        enu = np.column_stack([c.xy, np.zeros(c.n)])
        ll = plan.frame.to_geodetic(enu)
        for j in range(c.n):
            lat, lon = float(ll[j, 0]), float(ll[j, 1])
            items.append(TableItem(len(items), lat, lon, c.low, f"c{c.index} {j}^1"))
            items.append(TableItem(len(items), lat, lon, c.high, f"c{c.index} {j}^2"))
        base += c.n
    pads = plan.pads_geodetic()
    for g in range(plan.drones):
        items.append(
            TableItem(
                len(items), float(pads[g, 0]), float(pads[g, 1]), float(plan.pads[g, 2]), f"pad {g}"
            )
        )
    return WaypointTable(items=tuple(items), vertex_base=tuple(bases), vertices=base)
