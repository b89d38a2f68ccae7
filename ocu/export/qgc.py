"""QGroundControl files: ``.plan`` (JSON) and ``QGC WPL 110`` (text), one per drone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from ocu.export.mission import MissionItem

_FIRMWARE_ARDUPILOT = 3
_VEHICLE_QUADROTOR = 2


def wpl_text(items: list[MissionItem]) -> str:
    """``QGC WPL 110`` text: seq, current, frame, command, p1-p4, lat, lon, alt, autocontinue."""
    lines = ["QGC WPL 110"]
    for it in items:
        current = 1 if it.seq == 0 else 0
        p = "\t".join(f"{x:.8g}" for x in it.params)
        lines.append(
            f"{it.seq}\t{current}\t{it.frame}\t{it.command}\t{p}\t"
            f"{it.lat:.8f}\t{it.lon:.8f}\t{it.alt:.3f}\t1"
        )
    return "\n".join(lines) + "\n"


def qgc_plan(
    items: list[MissionItem], *, cruise_speed: float, hover_speed: float
) -> dict[str, Any]:
    """A QGroundControl ``.plan`` document. Home is ``plannedHomePosition``, not an item;
    DO_JUMP targets the ``doJumpId`` (1-based position among the items) of its seq."""
    home = items[0]
    body = items[1:]
    jump_id = {it.seq: n + 1 for n, it in enumerate(body)}
    out = []
    for n, it in enumerate(body):
        params: list[float | None] = [*it.params, it.lat, it.lon, it.alt]
        if it.command == mav.MAV_CMD_DO_JUMP:
            params = [float(jump_id[int(it.params[0])]), it.params[1], 0, 0, 0, 0, 0]
        out.append(
            {
                "type": "SimpleItem",
                "autoContinue": True,
                "command": it.command,
                "doJumpId": n + 1,
                "frame": it.frame,
                "params": params,
                "Altitude": it.alt,
                "AltitudeMode": 1,
                "AMSLAltAboveTerrain": None,
            }
        )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": _FIRMWARE_ARDUPILOT,
            "vehicleType": _VEHICLE_QUADROTOR,
            "cruiseSpeed": cruise_speed,
            "hoverSpeed": hover_speed,
            "plannedHomePosition": [home.lat, home.lon, home.alt],
            "items": out,
        },
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }


def write_qgc(
    directory: Path,
    drone: int,
    items: list[MissionItem],
    *,
    cruise_speed: float,
    hover_speed: float,
) -> list[Path]:
    plan_path = directory / f"drone_{drone}.plan"
    wpl_path = directory / f"drone_{drone}.waypoints"
    plan_path.write_text(
        json.dumps(qgc_plan(items, cruise_speed=cruise_speed, hover_speed=hover_speed), indent=2)
    )
    wpl_path.write_text(wpl_text(items))
    return [plan_path, wpl_path]
