"""One drone's cycle as a looping autopilot mission: the items QGC files and MAVLink carry.

Home at seq 0 (ArduPilot's convention), NAV_TAKEOFF to L above its pad, the transit to i^1,
the cycle's waypoints by the flying rules, then DO_JUMP back to i^1 forever (repeat -1).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from ocu.planning.plan import Plan
from ocu.planning.waypoint_table import WaypointTable

FRAME_GLOBAL = mav.MAV_FRAME_GLOBAL
FRAME_RELATIVE = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT


@dataclass(frozen=True, slots=True)
class MissionItem:
    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float
    name: str


def drone_mission(plan: Plan, table: WaypointTable, drone: int) -> list[MissionItem]:
    """The looping mission of global drone ``drone`` (``table``: its cell's)."""
    cell, i = plan.cell_of(drone)
    home = table.items[0]
    pad = table.items[table.pad_seq(drone)]
    items = [
        MissionItem(
            0,
            FRAME_GLOBAL,
            mav.MAV_CMD_NAV_WAYPOINT,
            (0, 0, 0, 0),
            home.lat,
            home.lon,
            home.alt,
            "home",
        ),
        MissionItem(
            1,
            FRAME_RELATIVE,
            mav.MAV_CMD_NAV_TAKEOFF,
            (0, 0, 0, 0),
            pad.lat,
            pad.lon,
            cell.low,
            f"takeoff at pad {drone}",
        ),
    ]
    loop_start = len(items)
    for wp in cell.cycle(i):
        seq = table.low_seq(wp.vertex) if int(wp.level) == 1 else table.high_seq(wp.vertex)
        t = table.items[seq]
        items.append(
            MissionItem(
                len(items),
                FRAME_RELATIVE,
                mav.MAV_CMD_NAV_WAYPOINT,
                (0, 0, 0, 0),
                t.lat,
                t.lon,
                t.alt,
                str(wp),
            )
        )
    items.append(
        MissionItem(
            len(items),
            FRAME_RELATIVE,
            mav.MAV_CMD_DO_JUMP,
            (float(loop_start), -1.0, 0, 0),
            0.0,
            0.0,
            0.0,
            f"jump to seq {loop_start} forever",
        )
    )
    return items
