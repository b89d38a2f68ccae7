"""Handing out a made :class:`~ocu.service.document.Document`: gzip-encoded when the client
accepts it (a browser always does), as it is otherwise."""

from __future__ import annotations

from fastapi import Request
from fastapi.responses import Response

from ocu.service.document import Document


def accepts_gzip(request: Request) -> bool:
    """Does ``Accept-Encoding`` take gzip (and not with ``q=0``)?"""
    for part in request.headers.get("accept-encoding", "").split(","):
        name, _, params = part.strip().partition(";")
        if name.strip().lower() in ("gzip", "*"):
            q = params.strip().removeprefix("q=").strip() if "q=" in params else "1"
            try:
                return float(q) > 0.0
            except ValueError:
                return False
    return False


def send(doc: Document, request: Request, media_type: str = "application/json") -> Response:
    headers = {"Vary": "Accept-Encoding"}
    if doc.gzipped is not None and accepts_gzip(request):
        headers["Content-Encoding"] = "gzip"
        return Response(doc.gzipped, media_type=media_type, headers=headers)
    return Response(doc.body, media_type=media_type, headers=headers)
