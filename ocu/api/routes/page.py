"""The operator's map at ``/``, the API docs at ``/docs`` and their files at ``/static``: all
served from the package (no CDN: a field laptop has no internet, and no other origin's script
may run beside the page's session)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC = Path(__file__).resolve().parents[1] / "static"

router = APIRouter(tags=["page"])


@router.get("/", include_in_schema=False)
def index() -> FileResponse:
    """The map page. ``?tiles=<url template>`` adds a background tile layer (off by default)."""
    return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})


@router.get("/docs", include_in_schema=False)
def docs() -> FileResponse:
    """Swagger UI over ``/openapi.json``, from the vendored swagger-ui-dist."""
    return FileResponse(STATIC / "docs.html", headers={"Cache-Control": "no-cache"})


def install(app: FastAPI) -> None:
    app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
