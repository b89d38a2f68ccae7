"""Drones (per airframe and per swarm ID) and coverage, from the read model (at most 0.25 s
old: :mod:`ocu.service.snapshot`), never built per request; gzip-encoded when the client
accepts it (the document was compressed once, when it was made)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import JSONResponse, Response

from ocu.api.deps import Ocu, Token
from ocu.api.documents import send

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


@router.get("/preflight")
def preflight(ocu: Ocu) -> dict[str, Any]:
    """The safe profile (each parameter's rule and why), the mode (``correct`` or
    ``refuse``) and every airframe's preflight verdict."""
    return ocu.preflight.json()


@router.post("/preflight/{sysid}", status_code=202, dependencies=[Token])
def recheck(ocu: Ocu, sysid: int) -> dict[str, Any]:
    """Check an airframe's parameters again now (after the operator changed them)."""
    if ocu.fleet.get(sysid) is None:
        raise HTTPException(404, f"airframe {sysid} has not been heard: nothing to check")
    ocu.preflight.recheck(sysid)
    return {"sysid": sysid, "state": "checking"}
