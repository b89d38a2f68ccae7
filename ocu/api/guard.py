"""The front door of every request, before any route runs or any body is read.

In order, for every HTTP request:

1. **Host.** Only the host names the OCU is configured to answer to (``[service]
   allowed_hosts``; loopback names by default). A DNS-rebinding page — a hostile name that
   resolves to 127.0.0.1 — is same-origin with the OCU in the browser; without this check it
   could read every GET. Refused: 400 with the allowed list.
2. **Credentials** of every request but GET, HEAD and OPTIONS (and the login at
   ``POST /api/session``): ``Authorization: Bearer <token>`` (or ``X-OCU-Token``), or the page's
   session cookie, which is HttpOnly (no script on the page can read it) and SameSite=Strict,
   and counts only with an ``Origin`` equal to the request's own (a page served by another
   local port is same-site and would carry the cookie). Refused: 401, nothing read.
3. **Body size** up to ``MAX_BODY_BYTES`` (413 beyond, declared or chunked) and time (408
   after ``BODY_TIMEOUT_S``), read here and handed to the application: FastAPI parses bodies
   of any size before a token dependency runs.
4. **Response headers** on every answer: a Content-Security-Policy that allows script only from
   the OCU's own files (never inline: a crafted query parameter that reached the DOM as HTML
   would run nothing), no framing, no MIME sniffing, no referrer.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import json
from collections.abc import Iterable
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_BODY_BYTES = 1 << 20  #: a mission with a detailed GeoJSON polygon fits many times over
BODY_TIMEOUT_S = 10.0  #: a body must arrive within this of its head, or 408 (no slow bodies)
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
LOGIN = ("POST", "/api/session")  #: checks the token itself; DELETE of it (logout) is open too
LOGOUT = ("DELETE", "/api/session")
SESSION_COOKIE = "ocu_session"
SESSION_MAX_AGE_S = 12 * 3600  #: one field shift
NO_TOKEN = "this request changes the mission: send the API token as 'Authorization: Bearer <token>'"
WRONG_TOKEN = "the API token is wrong"
CROSS_ORIGIN = (
    "the session cookie counts only for requests from the OCU's own page (Origin {origin!r} is "
    "not {own!r}): send the API token as 'Authorization: Bearer <token>'"
)
DEFAULT_HOSTS = ("127.0.0.1", "localhost", "::1")

#: script, style and connections only from the OCU itself; map tiles (?tiles=) from anywhere
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; "
    "img-src 'self' data: blob: http: https:; connect-src 'self'; font-src 'self'; "
    "object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)
SECURITY_HEADERS: list[tuple[bytes, bytes]] = [
    (b"content-security-policy", CSP.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
]


def session_value(token: str) -> str:
    """The session cookie for ``token``: derived from it (a page logged in stays logged in
    across OCU restarts; a new token ends every session), never the token itself."""
    return hmac.new(token.encode(), b"ocu-session-v1", hashlib.sha256).hexdigest()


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


def session_cookie(headers: dict[str, str]) -> str | None:
    for part in headers.get("cookie", "").split(";"):
        name, _, value = part.strip().partition("=")
        if name == SESSION_COOKIE and value:
            return value
    return None


def credentials_problem(headers: dict[str, str], token: str, scheme: str = "http") -> str | None:
    """Why a request may not change anything (None: a right token, or the page's session)."""
    given = given_token(headers)
    if given is not None:
        return token_problem(given, token)
    cookie = session_cookie(headers)
    if cookie is None:
        return NO_TOKEN
    if not hmac.compare_digest(cookie.encode(), session_value(token).encode()):
        return "the page's session is from another API token: enter the token again"
    own, origin = f"{scheme}://{headers.get('host', '')}", headers.get("origin", "")
    if origin != own:
        return CROSS_ORIGIN.format(origin=origin, own=own)
    return None


def host_name(host: str) -> str:
    """The name of a Host header, without its port ("[::1]:8080" -> "::1")."""
    if host.startswith("["):
        return host[1:].partition("]")[0]
    return host.rpartition(":")[0] if host.count(":") == 1 else host


class Guard:
    def __init__(
        self,
        app: ASGIApp,
        *,
        token: str,
        allowed_hosts: Iterable[str] = DEFAULT_HOSTS,
        max_body: int = MAX_BODY_BYTES,
        body_timeout_s: float = BODY_TIMEOUT_S,
    ) -> None:
        self.app, self.token, self.max_body = app, token, max_body
        self.body_timeout_s = body_timeout_s
        self.hosts = frozenset(h.lower() for h in allowed_hosts)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        send = _with_headers(send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        name = host_name(headers.get("host", "")).lower()
        if "*" not in self.hosts and name not in self.hosts:
            await _answer(
                send, 400,
                f"this OCU does not answer to the host name {name!r} (allowed: "
                f"{', '.join(sorted(self.hosts))}): open it by one of those, or add the name to "
                "[service] allowed_hosts",
            )  # fmt: skip
            return
        method = scope["method"]
        if method in SAFE_METHODS:
            await self.app(scope, receive, send)
            return
        if (method, scope["path"]) not in (LOGIN, LOGOUT):
            problem = credentials_problem(headers, self.token, scope.get("scheme", "http"))
            if problem is not None:
                await _answer(send, 401, problem, {"www-authenticate": "Bearer"})
                return
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > self.max_body:
            await _answer(send, 413, self._too_big())
            return
        chunks, size = [], 0
        deadline = asyncio.get_running_loop().time() + self.body_timeout_s
        while True:
            try:
                message = await asyncio.wait_for(
                    receive(), max(0.0, deadline - asyncio.get_running_loop().time())
                )
            except TimeoutError:
                await _answer(
                    send, 408,
                    f"the request body did not arrive within {self.body_timeout_s:g} s",
                    {"connection": "close"},
                )  # fmt: skip
                return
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


def _with_headers(send: Send) -> Send:
    async def wrapped(message: Message) -> None:
        if message["type"] == "http.response.start":
            message = {**message, "headers": [*message.get("headers", []), *SECURITY_HEADERS]}
        await send(message)

    return wrapped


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
