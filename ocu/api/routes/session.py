"""The page's session: the operator enters the API token once, the OCU answers with an HttpOnly
cookie, and the page never holds the token (no script on it, injected or not, can read it).

Clients other than the page send ``Authorization: Bearer <token>`` and need none of this.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request, Response, status
from pydantic import BaseModel, ConfigDict, Field

from ocu.api.guard import (
    SESSION_COOKIE,
    SESSION_MAX_AGE_S,
    credentials_problem,
    session_value,
    token_problem,
)

router = APIRouter(prefix="/api/session", tags=["session"])


class Login(BaseModel):
    model_config = ConfigDict(extra="forbid")
    token: str = Field(min_length=1, max_length=512, description="the OCU's API token")


@router.get("")
def session(request: Request) -> dict[str, Any]:
    """Does this browser hold a session that may change the mission?"""
    headers = {k.lower(): v for k, v in request.headers.items()}
    problem = credentials_problem(headers, request.app.state.token, request.url.scheme)
    return {"authenticated": problem is None, "detail": problem}


@router.post("", status_code=status.HTTP_204_NO_CONTENT)
def login(request: Request, body: Login) -> Response:
    """Check the token and set the session cookie (HttpOnly, SameSite=Strict, 12 h)."""
    problem = token_problem(body.token, request.app.state.token)
    if problem is not None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, problem)
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.set_cookie(
        SESSION_COOKIE, session_value(body.token), max_age=SESSION_MAX_AGE_S,
        path="/", httponly=True, samesite="strict", secure=request.url.scheme == "https",
    )  # fmt: skip
    return response


@router.delete("", status_code=status.HTTP_204_NO_CONTENT)
def logout() -> Response:
    """Forget this browser's session."""
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(SESSION_COOKIE, path="/", httponly=True, samesite="strict")
    return response
