"""The live safety monitor: separation and cross-track figures, active alarms."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["safety"])


@router.get("/safety", response_class=JSONResponse)
def safety(ocu: Ocu) -> JSONResponse:
    """Airborne drones now: the closest pair and its distance, the smallest distance ever
    flown (pair, time), the closest pairs with their minima, each drone's cross-track error
    against the leg it reports, the active separation / corridor alarms, and ``wind``: each
    autopilot's wind estimate against the mission's limit, its alarm and action. Alarm raises
    and clears are also in the event log (kinds ``separation``, ``corridor`` and ``wind``)."""
    return JSONResponse(ocu.safety.json() | {"wind": ocu.wind.json()})
