"""Drones (per airframe and per swarm ID) and coverage, from the read model (at most 0.25 s
old: :mod:`ocu.service.snapshot`), never built per request; gzip-encoded when the client
accepts it (the document was compressed once, when it was made)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import JSONResponse, Response

from ocu.api.deps import Ocu, Token
from ocu.api.documents import send
from ocu.errors import NotInPlan

router = APIRouter(prefix="/api", tags=["fleet"])


# async: the answer is bytes made already, so no worker thread is needed to hand them out
@router.get("/drones", response_class=JSONResponse)
async def drones(ocu: Ocu, request: Request) -> Response:
    """Every airframe heard, and every swarm ID of the plan with the airframe flying it."""
    return send(ocu.snapshot.document("drones"), request)


@router.get("/coverage", response_class=JSONResponse)
async def coverage(ocu: Ocu, request: Request) -> Response:
    """Per vertex: last visit, by which drone, time since, largest gap."""
    return send(ocu.snapshot.document("coverage"), request)


@router.get("/rotation")
def rotation(ocu: Ocu) -> dict[str, Any]:
    """The recharge rotation: per drone its forecast departure (``departs_in_s``: when its ID
    lands to change airframe, ``told`` when staggered) and return, the airframes on chargers
    and those refused as unable to fly a round; and the advisor's figures for this plan and its
    airframe profile (spares and chargers continuous coverage needs, the gap with fewer)."""
    return ocu.rotation_json()


@router.get("/preflight")
def preflight(ocu: Ocu) -> dict[str, Any]:
    """The safe profile (each parameter's rule and why), the mode (``correct`` or
    ``refuse``) and every airframe's preflight verdict, and the fence each airframe was
    last given (the fences themselves: ``/api/fence``)."""
    out = ocu.preflight.json()
    out["fence"] = {"margin_m": ocu.planbook.mission.plan.requirement_m,
                    "airframes": ocu.fences.json(drones=[])["airframes"]}  # fmt: skip
    return out


@router.get("/fence")
def fence(ocu: Ocu, drone: int | None = None) -> dict[str, Any]:
    """Each drone's fence (or one drone's): its points, ceiling, how far inside it the
    drone's legs are (``inner_m``) and how far a landing on its edge is from any other drone's
    leg (``breach_m``, safe when it keeps the plan's requirement); and what each airframe was
    last given."""
    plan = ocu.planbook.mission.plan
    if drone is not None and not 0 <= drone < plan.drones:
        raise NotInPlan(f"drone {drone} is not in this plan (0..{plan.drones - 1})")
    return ocu.fences.json(drones=None if drone is None else [drone])


@router.post("/preflight/{sysid}", status_code=202, dependencies=[Token])
def recheck(ocu: Ocu, sysid: int) -> dict[str, Any]:
    """Check an airframe's parameters again now (after the operator changed them)."""
    if ocu.fleet.get(sysid) is None:
        raise HTTPException(404, f"airframe {sysid} has not been heard: nothing to check")
    ocu.preflight.recheck(sysid)
    return {"sysid": sysid, "state": "checking"}
