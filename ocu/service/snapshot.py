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

The map page's stream reads a *view* of the drones document (:func:`page_view`: only what the
page shows, a quarter of the bytes): derived from the same build, only while a stream asks for
it, at most once per build whoever asks.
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


def _airframe_view(a: dict[str, Any]) -> dict[str, Any]:
    agent, pf = a["agent"], a["preflight"]
    lat, lon, alt, hdg = a["lat"], a["lon"], a["alt_rel_m"], a["heading_deg"]
    return {
        "sysid": a["sysid"], "lost": a["lost"], "mode": a["mode"], "armed": a["armed"],
        "lat": None if lat is None else round(lat, 7),
        "lon": None if lon is None else round(lon, 7),
        "alt_rel_m": None if alt is None else round(alt, 1),
        "heading_deg": None if hdg is None else round(hdg),
        "battery_pct": a["battery_pct"],
        "agent": {k: agent[k] for k in ("state", "leg_from", "leg_to")},
        "preflight": None if pf is None else {"state": pf.get("state"), "note": pf.get("note")},
    }  # fmt: skip


def page_view(doc: dict[str, Any]) -> dict[str, Any]:
    """The drones document as the map page reads it: each drone's airframe with what the page
    shows (positions to a centimetre), the spares and the link's warning."""
    drones = [
        {**{k: d[k] for k in ("drone", "cell", "swarm_id", "sysid")},
         "airframe": None if d["airframe"] is None else _airframe_view(d["airframe"])}
        for d in doc["drones"]
    ]  # fmt: skip
    link = doc.get("link") or {}
    spares = set(doc["spares"])
    return {
        "at": doc["at"], "drones": drones, "spares": doc["spares"],
        "link": {"warning": link.get("warning")}, "rotation": doc.get("rotation"),
        "spare_battery": {
            a["sysid"]: a["battery_pct"] for a in doc.get("airframes", ())
            if a["sysid"] in spares
        },
    }  # fmt: skip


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
        self._made: dict[str, Any] = {}  #: the last build of each document, as made
        #: views: name -> (the document it is made from, how)
        self._views: dict[str, tuple[str, Callable[[Any], Any]]] = {"page": ("drones", page_view)}
        self._viewed: dict[str, tuple[Any, bytes]] = {}  #: name -> (the build it was made of, JSON)
        self._view_lock = threading.Lock()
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
                    made = make()
                    doc = Document.of(dumps(made))
                except Exception:  # keep serving the last good one; the log says why
                    log.exception("building the %s document", name)
                    continue
                self._docs[name] = doc
                self._made[name] = made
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

    def view(self, name: str) -> bytes:
        """View ``name`` (``page``) of its document's last build, as JSON: made on the first
        ask after each build, then handed out as it is."""
        source, derive = self._views[name]
        self.document(source)  # (built at once if none was made yet)
        with self._view_lock:
            made = self._made[source]
            cached = self._viewed.get(name)
            if cached is not None and cached[0] is made:
                return cached[1]
            body = dumps(derive(made))
            self._viewed[name] = (made, body)
            return body

    def _run(self) -> None:
        while not self._stop.is_set():
            started = time.monotonic()
            self.refresh()
            self._stop.wait(max(0.0, self.period_s - (time.monotonic() - started)))
