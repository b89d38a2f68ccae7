"""``ocu plan``: build a plan, certify it, print the summary, export files."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Any

import typer

from ocu.cli.render import render_advice, render_cells_advice, render_summary
from ocu.config import LatLon, load_mission
from ocu.errors import CertificateError, OcuError, PlanError
from ocu.export.files import export_all
from ocu.planning.advisor import advise
from ocu.planning.endurance import ADVISE_HOURS, advise_spares, rotation_json
from ocu.planning.plan import build_plan
from ocu.planning.tiling import advise_tiling
from ocu.safety.envelope import check_corridor, load_envelope
from ocu.summary import PlannedMission, mission_json


def _latlon(text: str | None, what: str) -> dict[str, float] | None:
    if text is None:
        return None
    try:
        ll = LatLon.parse(text)
    except OcuError as exc:
        raise OcuError(f"--{what}: {exc}") from None
    return {"lat": ll.lat, "lon": ll.lon}


def plan_command(
    config: Annotated[Path | None, typer.Option("--config", "-c", help="mission TOML file")] = None,
    k: Annotated[int | None, typer.Option(help="drones (k >= 3)")] = None,
    n: Annotated[int | None, typer.Option(help="vertices (a multiple of k, > k)")] = None,
    site: Annotated[str | None, typer.Option(help="maintenance site LAT,LON")] = None,
    center: Annotated[str | None, typer.Option(help="area centre LAT,LON")] = None,
    radius: Annotated[float | None, typer.Option(help="area radius (m)")] = None,
    polygon: Annotated[Path | None, typer.Option(help="area as a GeoJSON polygon file")] = None,
    inset: Annotated[float | None, typer.Option(help="inset inside the area (m)")] = None,
    low: Annotated[float | None, typer.Option(help="low altitude L (m above home)")] = None,
    high: Annotated[float | None, typer.Option(help="high altitude H (m above home)")] = None,
    ceiling: Annotated[float | None, typer.Option(help="legal ceiling (m)")] = None,
    bearing: Annotated[float | None, typer.Option(help="bearing of vertex 0 (deg)")] = None,
    separation: Annotated[float | None, typer.Option(help="minimum separation (m)")] = None,
    corridor: Annotated[float | None, typer.Option(help="corridor allowance per drone (m)")] = None,
    reach: Annotated[
        float | None, typer.Option(help="farthest from the site a drone may fly (m)")
    ] = None,
    speed: Annotated[float | None, typer.Option(help="cruise speed (m/s)")] = None,
    pads: Annotated[str | None, typer.Option(help="pad layout: radial or site")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    export: Annotated[Path | None, typer.Option(help="write GeoJSON, QGC files, PNG here")] = None,
    advise_: Annotated[
        bool,
        typer.Option(
            "--advise",
            help="advise on n, H - L, radius, and the spares and chargers "
            "persistent coverage needs through recharges ([mission.airframe])",
        ),
    ] = False,
    envelope: Annotated[
        Path | None,
        typer.Option(help="measured corridor envelope (ocu envelope): refuse a corridor below it"),
    ] = None,
    wind_limit: Annotated[
        float | None, typer.Option(help="strongest steady wind the mission flies in (m/s)")
    ] = None,
    drones: Annotated[
        int | None,
        typer.Option(help="many cells: drones in all, tiled over the area (--k, --n per cell)"),
    ] = None,
    cell_radius: Annotated[
        float | None, typer.Option(help="many cells: each cell's radius (m; chosen if absent)")
    ] = None,
    coverage: Annotated[
        float | None,
        typer.Option(help="many cells: the coverage figure's distance to a vertex (m)"),
    ] = None,
) -> None:
    """Plan a mission, certify its clearance and print the summary (exit 2 if it fails)."""
    if config is None and k is None and drones is None:
        raise OcuError(
            "give --config FILE or the mission as flags (at least --k --n --site "
            "--center --radius --low --high, or --drones instead of --k --n for many cells)"
        )
    overrides: dict[str, Any] = {
        "k": k,
        "n": n,
        "site": _latlon(site, "site"),
        "low_m": low,
        "high_m": high,
        "ceiling_m": ceiling,
        "bearing_deg": bearing,
        "separation_m": separation,
        "corridor_m": corridor,
        "reach_m": reach,
        "cruise_speed_mps": speed,
        "area.radius_m": radius,
        "area.center": _latlon(center, "center"),
        "area.inset_m": inset,
        "area.polygon_geojson": str(polygon) if polygon else None,
        "pads.layout": pads,
        "wind_limit_mps": wind_limit,
    }
    if drones is not None or cell_radius is not None or coverage is not None:
        overrides |= {"cells.drones": drones, "cells.radius_m": cell_radius,
                      "cells.coverage_m": coverage}  # fmt: skip
    cells_advice = None
    if drones is not None and (k is None or n is None or cell_radius is None):
        one = k or 3  # any valid cell, to read the area, altitudes and requirement from
        base = overrides | {"k": one, "n": n or 2 * one, "cells.drones": one,
                            "cells.radius_m": cell_radius or 1.0}  # fmt: skip
        cells_advice = advise_tiling(
            load_mission(config, base).model_copy(update={"cells": None}), drones, k=k, n=n,
            radius=cell_radius,
        )  # fmt: skip
        chosen = cells_advice.chosen
        if chosen is None:
            raise PlanError(f"no plan of many cells: {cells_advice.words()}")
        overrides |= {"k": chosen.k, "n": chosen.n, "cells.radius_m": chosen.radius_m}
    cfg = load_mission(config, overrides)
    measured = None
    if envelope is not None:
        measured = check_corridor(cfg.corridor_m, cfg.wind_limit_mps, load_envelope(envelope))
    mission = PlannedMission.of(build_plan(cfg))
    report = mission.report
    advice = None
    if advise_ or not report.ok:
        c = mission.plan.cells[0]
        advice = advise(
            k=c.k,
            radius=c.radius,
            low=c.low,
            high=c.high,
            ceiling=cfg.ceiling_m,
            requirement=cfg.requirement_m,
        )
    rotation = advise_spares(mission.plan, hours=ADVISE_HOURS) if advise_ and report.ok else None
    if cfg.cells is not None and advise_ and cells_advice is None:
        cells_advice = advise_tiling(cfg.model_copy(update={"cells": None}), cfg.cells.drones)
    if as_json:
        doc = mission_json(mission)
        if cells_advice is not None:
            doc["cells_advice"] = {
                "words": cells_advice.words(),
                "chosen": None if cells_advice.chosen is None else asdict(cells_advice.chosen),
                "shapes": [asdict(x) | {"fits": x.fits} for x in cells_advice.shapes],
                "unclear_k": list(cells_advice.unclear),
            }
        if measured is not None:
            doc["corridor_measured_m"] = round(measured, 3)
        if rotation is not None:
            doc["rotation_advice"] = rotation_json(rotation)
        if advice is not None:
            doc["advice"] = {
                "best_n": advice.best.n,
                "words": advice.words(),
                "options": [
                    {"n": o.n, "clearance_m": o.clearance_m, "ok": o.ok} for o in advice.options
                ],
                "high_needed_m": advice.high_needed_m,
                "high_needed_n": advice.high_needed_n,
                "radius_needed_m": advice.radius_needed_m,
                "radius_needed_n": advice.radius_needed_n,
            }
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        render_summary(mission)
        if measured is not None:
            typer.echo(
                f"corridor {cfg.corridor_m:g} m covers the flight measured up to "
                f"{cfg.wind_limit_mps:g} m/s of wind ({measured:.2f} m at most, {envelope})"
            )
        if advice is not None:
            render_advice(advice)
        if cells_advice is not None:
            render_cells_advice(cells_advice)
        if rotation is not None:
            typer.echo(
                f"recharge rotation ({ADVISE_HOURS:g} h, {cfg.airframe.battery_wh:g} Wh "
                f"airframes, {cfg.airframe.charge_s:g} s to charge): {rotation.words()}"
            )
    if export is not None:
        if report.ok:
            try:
                written = export_all(mission, export)
            except OSError as exc:
                raise OcuError(f"cannot write the plan's files to {export}: {exc}") from None
            if not as_json:
                typer.echo(f"wrote {len(written)} files to {export}")
        else:
            typer.echo(f"not exporting to {export}: the plan fails its certificate", err=True)
    if not report.ok:
        raise CertificateError(report.verdict())
