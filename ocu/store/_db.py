"""The SQLite database: schema, WAL, and the few queries the OCU needs.

One connection shared by the service's threads behind a lock; every write is its own
transaction, so a crash loses at most the write in flight and never leaves a half row.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ocu.errors import StoreError
from ocu.store._records import Binding, CommandRecord, EditRecord, Event, PlanRecord

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS plans (
    id INTEGER PRIMARY KEY, created_at REAL NOT NULL, config TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS edits (
    id INTEGER PRIMARY KEY, plan_id INTEGER NOT NULL REFERENCES plans(id), at REAL NOT NULL,
    cell INTEGER NOT NULL, vertex INTEGER NOT NULL, lat REAL NOT NULL, lon REAL NOT NULL,
    accepted INTEGER NOT NULL, reason TEXT NOT NULL, min_m REAL
);
CREATE TABLE IF NOT EXISTS bindings (
    drone INTEGER PRIMARY KEY, sysid INTEGER NOT NULL, bound_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS commands (
    id INTEGER PRIMARY KEY, at REAL NOT NULL, kind TEXT NOT NULL, drone INTEGER,
    sysid INTEGER, status TEXT NOT NULL, detail TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY, at REAL NOT NULL, level TEXT NOT NULL, kind TEXT NOT NULL,
    message TEXT NOT NULL, drone INTEGER, sysid INTEGER, data TEXT
);
CREATE TABLE IF NOT EXISTS visits (
    cell INTEGER NOT NULL, vertex INTEGER NOT NULL, level INTEGER NOT NULL,
    drone INTEGER NOT NULL, at REAL NOT NULL, gap_s REAL,
    PRIMARY KEY (cell, vertex, level)
);
CREATE TABLE IF NOT EXISTS coverage_gaps (
    cell INTEGER NOT NULL, vertex INTEGER NOT NULL, largest_gap_s REAL NOT NULL,
    PRIMARY KEY (cell, vertex)
);
"""


class Database:
    """The OCU's state file. Thread-safe; each method is one transaction."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._conn = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        except (OSError, sqlite3.Error) as exc:
            raise StoreError(f"cannot open the database {path}: {exc}") from None
        self._lock = threading.RLock()
        with self._lock:
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            self._conn.execute("PRAGMA foreign_keys=ON")
            self._conn.executescript(_SCHEMA)
            row = self._conn.execute("SELECT value FROM meta WHERE key='schema'").fetchone()
            if row is None:
                self._conn.execute("INSERT INTO meta VALUES ('schema', ?)", (str(SCHEMA_VERSION),))
            elif int(row[0]) != SCHEMA_VERSION:
                raise StoreError(
                    f"{path} has schema {row[0]}, this OCU speaks {SCHEMA_VERSION}: "
                    "use another --db file or migrate it"
                )

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                yield self._conn
            except BaseException:
                self._conn.execute("ROLLBACK")
                raise
            self._conn.execute("COMMIT")

    # -- meta --------------------------------------------------------------------------------
    def get_meta(self, key: str) -> str | None:
        with self._lock:
            row = self._conn.execute("SELECT value FROM meta WHERE key=?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set_meta(self, key: str, value: str) -> None:
        with self._tx() as c:
            c.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    # -- plans and edits ---------------------------------------------------------------------
    def add_plan(self, config: dict[str, Any]) -> PlanRecord:
        now = time.time()
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO plans (created_at, config) VALUES (?, ?)", (now, json.dumps(config))
            )
            pid = int(cur.lastrowid or 0)
        return PlanRecord(pid, now, config)

    def current_plan(self) -> PlanRecord | None:
        with self._lock:
            row = self._conn.execute(
                "SELECT id, created_at, config FROM plans ORDER BY id DESC LIMIT 1"
            ).fetchone()
        return None if row is None else PlanRecord(int(row[0]), float(row[1]), json.loads(row[2]))

    def add_edit(
        self,
        plan_id: int,
        *,
        cell: int,
        vertex: int,
        lat: float,
        lon: float,
        accepted: bool,
        reason: str,
        min_m: float | None,
    ) -> EditRecord:
        now = time.time()
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO edits (plan_id, at, cell, vertex, lat, lon, accepted, reason, min_m)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (plan_id, now, cell, vertex, lat, lon, int(accepted), reason, min_m),
            )
            eid = int(cur.lastrowid or 0)
        return EditRecord(eid, plan_id, now, cell, vertex, lat, lon, accepted, reason, min_m)

    def edits(self, plan_id: int, *, accepted_only: bool = False) -> list[EditRecord]:
        sql = (
            "SELECT id, plan_id, at, cell, vertex, lat, lon, accepted, reason, min_m "
            "FROM edits WHERE plan_id=?"
            + (" AND accepted=1" if accepted_only else "")
            + " ORDER BY id"
        )
        with self._lock:
            rows = self._conn.execute(sql, (plan_id,)).fetchall()
        return [
            EditRecord(
                int(r[0]),
                int(r[1]),
                float(r[2]),
                int(r[3]),
                int(r[4]),
                float(r[5]),
                float(r[6]),
                bool(r[7]),
                str(r[8]),
                None if r[9] is None else float(r[9]),
            )
            for r in rows
        ]

    # -- bindings ----------------------------------------------------------------------------
    def bind(self, drone: int, sysid: int) -> Binding:
        now = time.time()
        with self._tx() as c:
            c.execute("DELETE FROM bindings WHERE sysid=? AND drone<>?", (sysid, drone))
            c.execute("INSERT OR REPLACE INTO bindings VALUES (?, ?, ?)", (drone, sysid, now))
        return Binding(drone, sysid, now)

    def bindings(self) -> list[Binding]:
        with self._lock:
            rows = self._conn.execute(
                "SELECT drone, sysid, bound_at FROM bindings ORDER BY drone"
            ).fetchall()
        return [Binding(int(r[0]), int(r[1]), float(r[2])) for r in rows]

    def clear_bindings(self) -> None:
        with self._tx() as c:
            c.execute("DELETE FROM bindings")

    # -- commands ----------------------------------------------------------------------------
    def add_command(
        self,
        kind: str,
        *,
        drone: int | None,
        sysid: int | None,
        status: str = "pending",
        detail: str = "",
    ) -> CommandRecord:
        now = time.time()
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO commands (at, kind, drone, sysid, status, detail) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (now, kind, drone, sysid, status, detail),
            )
            cid = int(cur.lastrowid or 0)
        return CommandRecord(cid, now, kind, drone, sysid, status, detail)

    def finish_command(self, cid: int, status: str, detail: str) -> None:
        with self._tx() as c:
            c.execute("UPDATE commands SET status=?, detail=? WHERE id=?", (status, detail, cid))

    def commands(self, *, kind: str | None = None, limit: int = 1000) -> list[CommandRecord]:
        sql = "SELECT id, at, kind, drone, sysid, status, detail FROM commands"
        args: tuple[Any, ...] = ()
        if kind is not None:
            sql += " WHERE kind=?"
            args = (kind,)
        sql += " ORDER BY id DESC LIMIT ?"
        with self._lock:
            rows = self._conn.execute(sql, (*args, limit)).fetchall()
        return [
            CommandRecord(
                int(r[0]),
                float(r[1]),
                str(r[2]),
                None if r[3] is None else int(r[3]),
                None if r[4] is None else int(r[4]),
                str(r[5]),
                str(r[6]),
            )
            for r in rows
        ]

    # -- events ------------------------------------------------------------------------------
    def add_event(
        self,
        level: str,
        kind: str,
        message: str,
        *,
        drone: int | None = None,
        sysid: int | None = None,
        data: dict[str, Any] | None = None,
    ) -> Event:
        now = time.time()
        with self._tx() as c:
            cur = c.execute(
                "INSERT INTO events (at, level, kind, message, drone, sysid, data) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (now, level, kind, message, drone, sysid, json.dumps(data) if data else None),
            )
            eid = int(cur.lastrowid or 0)
        return Event(eid, now, level, kind, message, drone, sysid, data)

    def events(self, *, after: int | None = None, limit: int = 200) -> list[Event]:
        """The ``limit`` events after id ``after``, oldest first (``after=0``: from the very
        first, so a reader can page through the whole log); without ``after`` the newest
        ``limit`` (the page a log view opens on)."""
        with self._lock:
            if after is not None:
                rows = self._conn.execute(
                    "SELECT id, at, level, kind, message, drone, sysid, data FROM events "
                    "WHERE id>? ORDER BY id ASC LIMIT ?",
                    (after, limit),
                ).fetchall()
            else:
                rows = self._conn.execute(
                    "SELECT id, at, level, kind, message, drone, sysid, data FROM events "
                    "ORDER BY id DESC LIMIT ?",
                    (limit,),
                ).fetchall()[::-1]
        return [
            Event(
                int(r[0]),
                float(r[1]),
                str(r[2]),
                str(r[3]),
                str(r[4]),
                None if r[5] is None else int(r[5]),
                None if r[6] is None else int(r[6]),
                None if r[7] is None else json.loads(r[7]),
            )
            for r in rows
        ]

    # -- coverage ----------------------------------------------------------------------------
    def record_visit(
        self,
        cell: int,
        vertex: int,
        level: int,
        drone: int,
        at: float,
        gap_s: float | None,
        largest_gap_s: float | None,
    ) -> None:
        with self._tx() as c:
            c.execute(
                "INSERT OR REPLACE INTO visits VALUES (?, ?, ?, ?, ?, ?)",
                (cell, vertex, level, drone, at, gap_s),
            )
            if largest_gap_s is not None:
                c.execute(
                    "INSERT OR REPLACE INTO coverage_gaps VALUES (?, ?, ?)",
                    (cell, vertex, largest_gap_s),
                )

    def visits(self) -> list[tuple[int, int, int, int, float]]:
        with self._lock:
            rows = self._conn.execute(
                "SELECT cell, vertex, level, drone, at FROM visits"
            ).fetchall()
        return [(int(r[0]), int(r[1]), int(r[2]), int(r[3]), float(r[4])) for r in rows]

    def largest_gaps(self) -> dict[tuple[int, int], float]:
        with self._lock:
            rows = self._conn.execute(
                "SELECT cell, vertex, largest_gap_s FROM coverage_gaps"
            ).fetchall()
        return {(int(r[0]), int(r[1])): float(r[2]) for r in rows}

    def clear_flight_state(self) -> None:
        """Forget coverage (a new plan starts a new mission); keep plans, commands, events."""
        with self._tx() as c:
            c.execute("DELETE FROM visits")
            c.execute("DELETE FROM coverage_gaps")
