"""The live stream for the UI: Server-Sent Events (EventSource reconnects by itself)."""

from __future__ import annotations

import asyncio
import json
import queue
from collections.abc import AsyncIterator

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from ocu.api.deps import Ocu

router = APIRouter(prefix="/api", tags=["stream"])


@router.get("/stream", response_class=StreamingResponse)
async def stream(
    request: Request,
    ocu: Ocu,
    period: float = Query(1.0, ge=0.1, le=10.0, description="seconds between drone updates"),
) -> StreamingResponse:
    """``event: drones`` every ``period`` seconds, ``event: event`` for each logged event."""
    sub = ocu.events.subscribe()

    async def gen() -> AsyncIterator[bytes]:
        try:
            yield b"retry: 1000\n\n"
            while not await request.is_disconnected():
                body = json.dumps(ocu.drones_json())
                yield f"event: drones\ndata: {body}\n\n".encode()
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

    return StreamingResponse(
        gen(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
