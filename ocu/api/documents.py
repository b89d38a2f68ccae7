"""Handing out a made :class:`~ocu.service.document.Document`: gzip-encoded when the client
accepts it (a browser always does), as it is otherwise."""

from __future__ import annotations

from fastapi import Request
from fastapi.responses import Response

from ocu.service.document import Document


def accepts_gzip(header: str) -> bool:
    """Does an ``Accept-Encoding`` value take gzip (RFC 9110 12.5.3: an explicit ``gzip``
    entry decides, else ``*``; ``q=0`` refuses; names and parameters are case-insensitive)?"""
    quality: dict[str, float] = {}
    for entry in header.split(","):
        name, *params = (p.strip() for p in entry.split(";"))
        q = 1.0
        for param in params:
            key, _, value = param.partition("=")
            if key.strip().lower() == "q":
                try:
                    q = float(value.strip())
                except ValueError:
                    q = 0.0  # a quality we cannot read: do not guess
        if name:
            quality[name.lower()] = q
    return quality.get("gzip", quality.get("*", 0.0)) > 0.0


def send(doc: Document, request: Request, media_type: str = "application/json") -> Response:
    headers = {"Vary": "Accept-Encoding"}
    if doc.gzipped is not None and accepts_gzip(request.headers.get("accept-encoding", "")):
        headers["Content-Encoding"] = "gzip"
        return Response(doc.gzipped, media_type=media_type, headers=headers)
    return Response(doc.body, media_type=media_type, headers=headers)
