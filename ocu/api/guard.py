"""The front door of every request that changes something, before any body is read.

FastAPI parses a body before the token dependency runs, and without a size limit: a client
without the token could make the OCU read and hold 100 MB (+190 MB of memory) and slow every
other request. This ASGI middleware checks the token of every request but GET, HEAD and OPTIONS
first (401, nothing read), then reads the body up to ``MAX_BODY_BYTES`` (413 beyond, whether
or not a Content-Length was sent) and hands the application the body it read.
"""

from __future__ import annotations

import hmac
import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_BODY_BYTES = 1 << 20  #: a mission with a detailed GeoJSON polygon fits many times over
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
NO_TOKEN = "this request changes the mission: send the API token as 'Authorization: Bearer <token>'"
WRONG_TOKEN = "the API token is wrong"


def token_problem(given: str | None, expected: str) -> str | None:
    """Why a request's token does not let it change anything (None: it does)."""
    if not given:
        return NO_TOKEN
    if not hmac.compare_digest(given.encode(), expected.encode()):
        return WRONG_TOKEN
    return None


def given_token(headers: dict[str, str]) -> str | None:
    auth = headers.get("authorization", "")
    scheme, _, credentials = auth.partition(" ")
    if scheme.lower() == "bearer" and credentials.strip():
        return credentials.strip()
    return headers.get("x-ocu-token") or None


class Guard:
    def __init__(self, app: ASGIApp, *, token: str, max_body: int = MAX_BODY_BYTES) -> None:
        self.app, self.token, self.max_body = app, token, max_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in SAFE_METHODS:
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        problem = token_problem(given_token(headers), self.token)
        if problem is not None:
            await _answer(send, 401, problem, {"www-authenticate": "Bearer"})
            return
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > self.max_body:
            await _answer(send, 413, self._too_big())
            return
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break  # the client left
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body:
                await _answer(send, 413, self._too_big())
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _too_big(self) -> str:
        return f"request body larger than {self.max_body} bytes: send less (a mission is small)"


async def _answer(
    send: Send, status: int, detail: str, extra: dict[str, str] | None = None
) -> None:
    payload = json.dumps({"detail": detail}).encode()
    headers: list[Any] = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(payload)).encode()),
    ]
    headers += [(k.encode(), v.encode()) for k, v in (extra or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": payload})
