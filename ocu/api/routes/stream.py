"""The live stream for the UI: Server-Sent Events (EventSource reconnects by itself).

Every stream sends the read model's drones document (:mod:`ocu.service.snapshot`: made once
for all, never per client; 200 clients at 0.1 s used to cost a core, each serialising the whole
fleet), and at most ``max_streams`` streams are open at once (503 beyond, saying so).
"""

from __future__ import annotations

import asyncio
import json
import queue
import weakref
from collections.abc import AsyncIterator
from typing import Literal

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import StreamingResponse

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["stream"])

MIN_PERIOD_S = 0.1
#: the open streams' generators (one never started, its client gone, drops out by itself)
_OPEN: weakref.WeakSet[AsyncIterator[bytes]] = weakref.WeakSet()


@router.get(
    "/stream",
    response_class=StreamingResponse,
    responses={503: {"description": "too many live streams open"}},
)
async def stream(
    request: Request,
    ocu: Ocu,
    period: float = Query(
        1.0, ge=MIN_PERIOD_S, le=10.0, description="seconds between drone updates"
    ),
    view: Literal["full", "page"] = Query(
        "full",
        description="the drones document whole (full: as GET /api/drones), or only what the "
        "map page shows (page: each drone's airframe position, heading, state, leg, battery and "
        "preflight, the spares and the link's warning; a quarter of the bytes)",
    ),
) -> StreamingResponse:
    """``event: drones`` every ``period`` seconds, ``event: event`` for each logged event."""
    cap = ocu.settings.max_streams
    if len(_OPEN) >= cap:
        raise HTTPException(
            503,
            f"{cap} live streams are open already (the [service] max_streams limit): close a "
            "page or raise the limit",
            headers={"Retry-After": "5"},
        )

    async def gen() -> AsyncIterator[bytes]:
        sub = ocu.events.subscribe()
        try:
            yield b"retry: 1000\n\n"
            while not await request.is_disconnected():
                body = ocu.snapshot.get("drones") if view == "full" else ocu.snapshot.view(view)
                yield b"event: drones\ndata: " + body + b"\n\n"
                deadline = asyncio.get_running_loop().time() + period
                while asyncio.get_running_loop().time() < deadline:
                    try:
                        e = sub.get_nowait()
                    except queue.Empty:
                        await asyncio.sleep(0.05)
                        continue
                    yield f"id: {e.id}\nevent: event\ndata: {json.dumps(e.json())}\n\n".encode()
        finally:
            ocu.events.unsubscribe(sub)

    body = gen()
    _OPEN.add(body)
    return StreamingResponse(
        body,
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
