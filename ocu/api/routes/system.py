"""Health and the event log."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Query

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["system"])

SQLITE_INT_MAX = 2**63 - 1  #: event ids are SQLite integers; larger bounds overflow the driver


@router.get("/health")
async def health(ocu: Ocu) -> dict[str, Any]:  # async: a few figures, no thread hop needed
    """Is the OCU up, and what does it see."""
    return ocu.health()


@router.get("/events")
def events(
    ocu: Ocu,
    after: int | None = Query(
        None,
        ge=0,
        le=SQLITE_INT_MAX,
        description="only events with a larger id, oldest first (0: page from the first "
        "event); omitted: the newest `limit` events",
    ),
    limit: int = Query(200, ge=1, le=5000),
) -> list[dict[str, Any]]:
    """The event log, oldest first."""
    return [e.json() for e in ocu.events.recent(after=after, limit=limit)]
