"""Drones (per airframe and per swarm ID) and coverage, from the read model (at most 0.25 s
old: :mod:`ocu.service.snapshot`), never built per request; gzip-encoded when the client
accepts it (the document was compressed once, when it was made)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response

from ocu.api.deps import Ocu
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
