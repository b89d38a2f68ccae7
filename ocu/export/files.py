"""``ocu plan --export DIR``: every file of a plan in one folder."""

from __future__ import annotations

import json
from pathlib import Path

from ocu.export.geojson import plan_geojson
from ocu.export.mission import drone_mission
from ocu.export.qgc import write_qgc
from ocu.planning.waypoint_table import cell_tables
from ocu.summary import PlannedMission, mission_json


def export_all(m: PlannedMission, directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    gj = directory / "plan.geojson"
    gj.write_text(json.dumps(plan_geojson(m.plan, m.report)))
    written.append(gj)
    summary = directory / "plan.json"
    summary.write_text(json.dumps(mission_json(m), indent=2))
    written.append(summary)
    tables = cell_tables(m.plan)
    cfg = m.plan.config
    for g in range(m.plan.drones):
        items = drone_mission(m.plan, tables[m.plan.cell_of(g)[0].index], g)
        written += write_qgc(
            directory, g, items, cruise_speed=cfg.cruise_speed_mps, hover_speed=cfg.cruise_speed_mps
        )
    from ocu.export.plot import plot_plan  # matplotlib: 0.4 s to import, only when plotting

    written.append(plot_plan(m.plan, m.report, directory / "plan.png"))
    return written
