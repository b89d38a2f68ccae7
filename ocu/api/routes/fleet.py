"""Drones (per airframe and per swarm ID) and coverage."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["fleet"])


@router.get("/drones")
def drones(ocu: Ocu) -> dict[str, Any]:
    """Every airframe heard, and every swarm ID of the plan with the airframe flying it."""
    return ocu.drones_json()


@router.get("/coverage")
def coverage(ocu: Ocu) -> list[dict[str, Any]]:
    """Per vertex: last visit, by which drone, time since, largest gap."""
    return ocu.coverage.json(time.time())
