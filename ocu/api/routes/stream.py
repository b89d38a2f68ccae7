"""The live stream for the UI: Server-Sent Events (EventSource reconnects by itself).

Every stream sends the same drones document: it is serialised once per ``SHARED_S`` for all
of them (200 clients at 0.1 s used to cost a core, each serialising the whole fleet), and at
most ``max_streams`` streams are open at once (503 beyond, saying so).
"""

from __future__ import annotations

import asyncio
import json
import queue
import time
import weakref
from collections.abc import AsyncIterator

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import StreamingResponse

from ocu.api.deps import Ocu
from ocu.service.ocu import OcuService

router = APIRouter(prefix="/api", tags=["stream"])

SHARED_S = 0.1  #: streams share one serialised drones document this long
MIN_PERIOD_S = 0.1


class _Shared:
    """The drones document as SSE bytes, made at most once per ``SHARED_S``."""

    def __init__(self) -> None:
        self.at, self.body = -1.0, b""
        #: the open streams' generators (one never started, its client gone, drops out by itself)
        self.open: weakref.WeakSet[AsyncIterator[bytes]] = weakref.WeakSet()

    def drones(self, ocu: OcuService) -> bytes:
        now = time.monotonic()
        if now - self.at >= SHARED_S:
            self.body = f"event: drones\ndata: {json.dumps(ocu.drones_json())}\n\n".encode()
            self.at = now
        return self.body


def _shared(request: Request) -> _Shared:
    state = request.app.state
    if not hasattr(state, "stream_shared"):
        state.stream_shared = _Shared()
    shared: _Shared = state.stream_shared
    return shared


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
) -> StreamingResponse:
    """``event: drones`` every ``period`` seconds, ``event: event`` for each logged event."""
    shared = _shared(request)
    cap = ocu.settings.max_streams
    if len(shared.open) >= cap:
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
                yield shared.drones(ocu)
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
    shared.open.add(body)
    return StreamingResponse(
        body,
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
