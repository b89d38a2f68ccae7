"""Injected dependencies: the running service and the token guard of changing requests."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from ocu.api.guard import credentials_problem
from ocu.service.ocu import OcuService

_bearer = HTTPBearer(auto_error=False, description="the OCU API token")


async def get_ocu(request: Request) -> OcuService:
    """(async: FastAPI would hand a plain function to a worker thread on every request)"""
    ocu: OcuService = request.app.state.ocu
    return ocu


def require_token(
    request: Request,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """Every request that changes something carries ``Authorization: Bearer <token>`` (or
    comes from the OCU's own page with its session cookie)."""
    expected: str = request.app.state.token
    headers = {k.lower(): v for k, v in request.headers.items()}
    # (the Guard middleware has checked it already: this is the route's own lock)
    problem = credentials_problem(headers, expected, request.url.scheme)
    if problem is not None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, problem, headers={"WWW-Authenticate": "Bearer"}
        )


Ocu = Annotated[OcuService, Depends(get_ocu)]
Token = Depends(require_token)
