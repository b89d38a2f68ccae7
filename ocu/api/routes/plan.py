"""The plan: read it, move a vertex (the edit check decides), make a new one."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import PurePath
from typing import Any

from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field

from ocu.api.deps import Ocu, Token
from ocu.api.documents import send
from ocu.config import MissionConfig
from ocu.errors import NotInPlan
from ocu.export.geojson import plan_geojson
from ocu.planning.waypoint_table import waypoint_table
from ocu.service.document import Document
from ocu.summary import clearance_json, mission_json

router = APIRouter(prefix="/api/plan", tags=["plan"])


class VertexMove(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    lat: float = Field(ge=-90.0, le=90.0)
    lon: float = Field(ge=-180.0, le=180.0)


@router.get("", response_class=JSONResponse)
async def read_plan_route(ocu: Ocu, request: Request) -> Response:
    """Vertices, cycles, schedule, revisit figures and the clearance certificate."""
    return send(await _rendering(ocu, "plan", lambda: _json(read_plan(ocu))), request)


async def _rendering(ocu: Ocu, name: str, make: Callable[[], bytes]) -> Document:
    """Made already: at once, on the event loop; else made on a worker thread."""
    doc = ocu.planbook.peek(name)
    if doc is None:
        doc = await run_in_threadpool(ocu.planbook.cached, name, make)
    return doc


def _json(doc: Any) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


def read_plan(ocu: Ocu) -> dict[str, Any]:
    m = ocu.planbook.mission
    doc = mission_json(m)
    doc["plan_id"] = ocu.planbook.plan_id
    doc["edits"] = [list(e) for e in m.plan.edits]
    doc["cycles"] = [
        {
            "drone": c.first_drone + i,
            "cell": c.index,
            "swarm_id": i,
            "waypoints": [str(w) for w in c.cycle(i)],
        }
        for c in m.plan.cells
        for i in range(c.k)
    ]
    return doc


@router.get("/geojson", response_class=JSONResponse)
async def read_geojson(ocu: Ocu, request: Request) -> Response:
    m = ocu.planbook.mission
    doc = await _rendering(ocu, "geojson", lambda: _json(plan_geojson(m.plan, m.report)))
    return send(doc, request, "application/geo+json")


@router.get("/waypoints")
def read_table(ocu: Ocu, cell: int = Query(0, ge=0)) -> list[dict[str, Any]]:
    """The waypoint table every drone of a cell receives, in wire order."""
    plan = ocu.planbook.mission.plan
    if cell >= len(plan.cells):
        raise NotInPlan(f"cell {cell} does not exist (0..{len(plan.cells) - 1})")
    table = waypoint_table(plan, cell)
    return [
        {"seq": t.seq, "lat": t.lat, "lon": t.lon, "alt_m": t.alt, "name": t.name}
        for t in table.items
    ]


@router.post(
    "/cells/{cell}/vertices/{vertex}",
    dependencies=[Token],
    responses={409: {"description": "rejected: the reason and the clearance it would have had"}},
)
def move_vertex(
    ocu: Ocu, move: VertexMove, cell: int = Path(ge=0), vertex: int = Path(ge=0)
) -> JSONResponse:
    """Move one vertex (Section VI). Accepted edits are pushed to every drone."""
    verdict = ocu.planbook.move_vertex(cell=cell, vertex=vertex, lat=move.lat, lon=move.lon)
    body = {
        "accepted": verdict.accepted,
        "reason": verdict.reason,
        "clearance": clearance_json(verdict.report),
        "check_ms": verdict.elapsed_s * 1e3,
    }
    return JSONResponse(body, status_code=200 if verdict.accepted else 409)


@router.post("", dependencies=[Token], responses={409: {"description": "drones are flying"}})
def new_plan(ocu: Ocu, config: MissionConfig) -> dict[str, Any]:
    """Replace the plan (only while nothing flies; a failing plan is refused). Over REST an
    area polygon is GeoJSON in the body, never a path: a path would let a client make the
    server open any file it can read."""
    if isinstance(config.area.polygon_geojson, PurePath):
        raise HTTPException(
            422, "area.polygon_geojson must be a GeoJSON object in the request body, not a path "
            "to a file on the OCU's machine",
        )  # fmt: skip
    ocu.new_plan(config)
    return read_plan(ocu)
