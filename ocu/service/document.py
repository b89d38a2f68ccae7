"""A serialised document the API hands out as it is: its JSON, and its gzip encoding made once
(the read model's documents, the plan's renderings), so no request compresses anything."""

from __future__ import annotations

import gzip
from dataclasses import dataclass

GZIP_FROM = 4096  #: smaller documents are sent as they are
GZIP_LEVEL = 1  #: a megabyte in ~10 ms, a tenth of its size (JSON of many alike drones)


@dataclass(frozen=True, slots=True)
class Document:
    """One serialised document, and its gzip encoding if it is worth one."""

    body: bytes
    gzipped: bytes | None

    @classmethod
    def of(cls, body: bytes) -> Document:
        if len(body) < GZIP_FROM:
            return cls(body, None)
        return cls(body, gzip.compress(body, compresslevel=GZIP_LEVEL, mtime=0))
