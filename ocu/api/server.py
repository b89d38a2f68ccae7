"""The HTTP server of ``ocu serve`` and ``ocu demo``: uvicorn with limits a hostile client
cannot wear down.

uvicorn bounds little by default: a connection that never finishes its request head is kept
forever (400 idle or half-sent connections stayed open), and there is no cap on connections.
Here:

- a connection must send a whole request head within ``header_timeout_s`` of opening, or of
  its previous answer, or it is closed (uvicorn's own keep-alive timeout only covers a
  connection that sends nothing at all after an answer);
- past ``limit_concurrency`` open connections or running requests, a request is answered 503
  at once;
- a request body must arrive within ``header_timeout_s`` too (see :class:`ocu.api.guard.Guard`);
- live streams are capped separately (``max_streams``, :mod:`ocu.api.routes.stream`).
"""

from __future__ import annotations

import asyncio
from typing import Any

import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

HEADER_TIMEOUT_S = 10.0
LIMIT_CONCURRENCY = 200
KEEP_ALIVE_S = 5.0


class _HeadDeadline:
    """A deadline for each request head (a mixin over uvicorn's HTTP/1.1 protocol)."""

    header_timeout_s = HEADER_TIMEOUT_S
    cycle: Any
    loop: asyncio.AbstractEventLoop
    transport: asyncio.Transport

    def connection_made(self, transport: asyncio.Transport) -> None:
        self._head_timer: asyncio.TimerHandle | None = None
        super().connection_made(transport)  # type: ignore[misc]
        self._arm_head()

    def _arm_head(self) -> None:
        self._disarm_head()
        self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_expired)

    def _disarm_head(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_came(self) -> None:
        if self.cycle is not None and not self.cycle.response_complete:
            self._disarm_head()  # a whole head came: the request runs

    def on_response_complete(self) -> None:
        super().on_response_complete()  # type: ignore[misc]
        if not self.transport.is_closing() and (self.cycle is None or self.cycle.response_complete):
            self._arm_head()  # the next head, if any, has the same time

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_head()
        super().connection_lost(exc)  # type: ignore[misc]

    def _head_expired(self) -> None:
        self._head_timer = None
        if self.cycle is None or self.cycle.response_complete:
            self.transport.close()


class _HttpToolsHeadTimeout(_HeadDeadline, HttpToolsProtocol):  # type: ignore[misc]
    """uvicorn's httptools protocol: the request head parsed in C. With 1000 live drones the
    pure-Python h11 parser was a third of the API's time under the GIL, which the MAVLink
    threads share (py-spy, ``bench/ocu_rest.py``)."""

    def on_headers_complete(self) -> None:
        super().on_headers_complete()
        self._head_came()


def server_config(
    app: Any,
    *,
    host: str,
    port: int,
    log_level: str = "info",
    header_timeout_s: float = HEADER_TIMEOUT_S,
    limit_concurrency: int = LIMIT_CONCURRENCY,
) -> uvicorn.Config:
    protocol = type("HeadTimeout", (_HttpToolsHeadTimeout,), {"header_timeout_s": header_timeout_s})
    return uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level=log_level,
        access_log=False,
        http=protocol,
        limit_concurrency=limit_concurrency,
        timeout_keep_alive=int(KEEP_ALIVE_S),
        backlog=128,
    )
