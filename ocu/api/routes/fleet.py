"""Drones (per airframe and per swarm ID) and coverage, from the read model (at most 0.25 s
old: :mod:`ocu.service.snapshot`), never built per request."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["fleet"])


@router.get("/drones", response_class=JSONResponse)
def drones(ocu: Ocu) -> Response:
    """Every airframe heard, and every swarm ID of the plan with the airframe flying it."""
    return Response(ocu.snapshot.get("drones"), media_type="application/json")


@router.get("/coverage", response_class=JSONResponse)
def coverage(ocu: Ocu) -> Response:
    """Per vertex: last visit, by which drone, time since, largest gap."""
    return Response(ocu.snapshot.get("coverage"), media_type="application/json")
