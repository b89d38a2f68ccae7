"""The event log: persisted in SQLite, fanned out live to stream subscribers."""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
from typing import Any

from ocu.store import Database, Event

log = logging.getLogger("ocu.events")


class EventLog:
    """Append-only log of what happened, with live subscribers (bounded queues)."""

    def __init__(self, db: Database) -> None:
        self._db = db
        self._subs: list[queue.Queue[Event]] = []
        self._lock = threading.Lock()

    def emit(
        self,
        level: str,
        kind: str,
        message: str,
        *,
        drone: int | None = None,
        sysid: int | None = None,
        data: dict[str, Any] | None = None,
    ) -> Event:
        event = self._db.add_event(level, kind, message, drone=drone, sysid=sysid, data=data)
        getattr(log, "warning" if level != "info" else "info")("%s: %s", kind, message)
        with self._lock:
            subs = list(self._subs)
        for q in subs:  # a slow subscriber loses events; it never blocks the OCU
            with contextlib.suppress(queue.Full):
                q.put_nowait(event)
        return event

    def subscribe(self, maxsize: int = 1000) -> queue.Queue[Event]:
        q: queue.Queue[Event] = queue.Queue(maxsize)
        with self._lock:
            self._subs.append(q)
        return q

    def unsubscribe(self, q: queue.Queue[Event]) -> None:
        with self._lock:
            if q in self._subs:
                self._subs.remove(q)

    def recent(self, *, after: int | None = None, limit: int = 200) -> list[Event]:
        return self._db.events(after=after, limit=limit)
