"""Drones (per airframe and per swarm ID) and coverage."""

from __future__ import annotations

import time

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["fleet"])


@router.get("/drones", response_class=JSONResponse)
def drones(ocu: Ocu) -> JSONResponse:
    """Every airframe heard, and every swarm ID of the plan with the airframe flying it."""
    return JSONResponse(ocu.drones_json())


@router.get("/coverage", response_class=JSONResponse)
def coverage(ocu: Ocu) -> JSONResponse:
    """Per vertex: last visit, by which drone, time since, largest gap."""
    return JSONResponse(ocu.coverage.json(time.time()))
