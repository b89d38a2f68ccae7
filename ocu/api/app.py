"""The FastAPI application: routes, error mapping, OpenAPI at /docs."""

from __future__ import annotations

import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from ocu.api.guard import Guard
from ocu.api.routes import commands, fleet, page, plan, safety, session, stream, system
from ocu.errors import OcuError
from ocu.service.ocu import OcuService


def create_app(ocu: OcuService, token: str) -> FastAPI:
    app = FastAPI(
        title="circulant-swarm OCU",
        description="Ground station for k drones flying a circulant digraph G_n(1, k-1). "
        "Changing requests need `Authorization: Bearer <token>`.",
        version="0.1.0",
        docs_url=None,  # served from the package by routes/page.py, not from a CDN
        redoc_url=None,
    )
    app.state.ocu = ocu
    app.state.token = token
    # the host name, the token and the body size before any body is read; security headers
    app.add_middleware(
        Guard,
        token=token,
        allowed_hosts=ocu.settings.host_names(),
        body_timeout_s=ocu.settings.http_header_timeout_s,
    )

    @app.exception_handler(OcuError)
    async def _ocu_error(request: Request, exc: OcuError) -> JSONResponse:
        """Each error its own status (the tree in :mod:`ocu.errors`), its message the reason."""
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        """422 with the reasons, as valid JSON: the rejected input may hold NaN or Infinity
        (JSON has neither), which made FastAPI's own handler answer 500."""
        return JSONResponse({"detail": _json_safe(jsonable_encoder(exc.errors()))}, 422)

    for module in (system, session, plan, fleet, safety, commands, stream):
        app.include_router(module.router)
    page.install(app)
    return app


def _json_safe(value: Any) -> Any:
    """``value`` with every non-finite float written as text ("nan", "inf", "-inf")."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value
