"""The read model: what the API's hot reads and the live stream serve, built by one thread.

``/api/drones`` and ``/api/coverage`` used to build the whole fleet's JSON per request, under
the GIL beside the MAVLink threads: at 100 requests/s and 250 drones the API served 40 of them
and p99 reached 30 s. Now one thread serialises each document every ``PERIOD_S`` (the rate
positions are asked at) and every read hands out the same bytes; the stream sends them too.
A document is at most ``PERIOD_S`` old, and says when it was made (``at``).

With 1000 live drones the drones document is over a megabyte, four times a second: it is
serialised with orjson (the standard library's encoder took a quarter of the service's GIL time
there) and compressed once, so each client that accepts gzip gets a tenth of the bytes without
any per-request work.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import orjson

from ocu.service.document import Document

log = logging.getLogger("ocu.snapshot")

PERIOD_S = 0.25  #: the positions' own rate (ocu.service.telemetry): nothing fresher to show


def dumps(doc: Any) -> bytes:
    """JSON as the API sends it (NaN and infinities become null: JSON has neither)."""
    return orjson.dumps(doc, option=orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY)


class Snapshot:
    """The drones and coverage documents as JSON bytes, rebuilt every ``period_s``."""

    def __init__(
        self,
        *,
        drones: Callable[[], dict[str, Any]],
        coverage: Callable[[], Any],
        period_s: float = PERIOD_S,
    ) -> None:
        self._make = {"drones": drones, "coverage": coverage}
        self._docs: dict[str, Document] = {}
        self.period_s = period_s
        self.builds = 0  #: documents made so far (health and tests)
        self._lock = threading.Lock()  # one build at a time (the thread, or a first read)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> Snapshot:
        self._thread = threading.Thread(target=self._run, name="ocu snapshot", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def refresh(self) -> None:
        """Rebuild every document now (also after a new plan, so no read sees the old one)."""
        with self._lock:
            for name, make in self._make.items():
                try:
                    doc = Document.of(dumps(make()))
                except Exception:  # keep serving the last good one; the log says why
                    log.exception("building the %s document", name)
                    continue
                self._docs[name] = doc
                self.builds += 1

    def document(self, name: str) -> Document:
        """The last ``name`` document (built at once if none was made yet)."""
        doc = self._docs.get(name)
        if doc is None:
            self.refresh()
            doc = self._docs[name]
        return doc

    def get(self, name: str) -> bytes:
        """The last ``name`` document's JSON."""
        return self.document(name).body

    def _run(self) -> None:
        while not self._stop.is_set():
            started = time.monotonic()
            self.refresh()
            self._stop.wait(max(0.0, self.period_s - (time.monotonic() - started)))
