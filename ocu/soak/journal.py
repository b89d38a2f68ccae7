"""What a soak did and saw: its journal, and the checks that the OCU's database loses nothing.

Every event the OCU ever showed through its API is kept here; after each crash and at the end
the database must still hold each of them unchanged. The SIGKILLed database is checked on a
copy (file, ``-wal`` and ``-shm`` together), so the restarted OCU itself recovers from the
crashed write-ahead log rather than from one this check has already replayed.
"""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Journal:
    """What the harness did and saw, for the report. Times are the recording's sim seconds."""

    actions: list[dict[str, Any]] = field(default_factory=list)
    losses: list[dict[str, Any]] = field(default_factory=list)  #: airframes killed in the air
    replacements: list[dict[str, Any]] = field(default_factory=list)  #: spares bound, when
    commands: list[dict[str, Any]] = field(default_factory=list)  #: REST commands and outcomes
    restarts: list[dict[str, Any]] = field(default_factory=list)
    events: dict[int, dict[str, Any]] = field(default_factory=dict)  #: every event seen, by id
    missing_events: list[int] = field(default_factory=list)
    changed_events: list[int] = field(default_factory=list)
    final_integrity: str = "not checked"
    unreachable: int = 0  #: API calls that met a dead or busy OCU (retried)
    wall_s: float = 0.0
    sim_s: float = 0.0

    def _of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events.values() if e["kind"] == kind]

    @property
    def swaps(self) -> int:
        """Charged airframes the OCU gave a tired drone's ID (its rotation)."""
        return len(self._of("swap"))

    @property
    def staggered(self) -> int:
        """Drones the OCU landed early so that neighbours are not away together."""
        return len(self._of("stagger"))

    @property
    def refused(self) -> list[int]:
        """Airframes the OCU refused as unable to fly one round."""
        return sorted({int(e["sysid"]) for e in self._of("cannot_fly") if e.get("sysid")})

    def keep(self, got: dict[int, dict[str, Any]]) -> None:
        """Compare what the OCU shows now with everything it showed before, then keep it."""
        self.compare(got)
        self.events.update(got)

    def compare(self, got: dict[int, dict[str, Any]], *, complete: bool = True) -> None:
        """An event seen before must be in ``got`` (if ``complete``) and unchanged."""
        for i, old in self.events.items():
            new = got.get(i)
            if new is None:
                if complete and i not in self.missing_events:
                    self.missing_events.append(i)
            elif _key(new) != _key(old) and i not in self.changed_events:
                self.changed_events.append(i)


def _key(e: dict[str, Any]) -> tuple[Any, Any, Any]:
    return (e["kind"], e["message"], e.get("drone"))


def check_database(db: Path, journal: Journal) -> str:
    """``PRAGMA integrity_check`` of a copy of the (dead) OCU's database, and every event the
    journal holds compared with the copy's. Returns the integrity verdict ("ok" when sound)."""
    with tempfile.TemporaryDirectory(prefix="soak-db-") as tmp:
        copy = Path(tmp) / db.name
        for suffix in ("", "-wal", "-shm"):
            src = db.with_name(db.name + suffix)
            if src.exists():
                shutil.copy2(src, copy.with_name(copy.name + suffix))
        try:
            with contextlib.closing(sqlite3.connect(copy, timeout=5.0)) as conn:
                verdict = str(conn.execute("PRAGMA integrity_check").fetchone()[0])
                rows = conn.execute("SELECT id, kind, message, drone FROM events").fetchall()
        except sqlite3.Error as exc:
            return f"cannot open the database: {exc}"
    stored = {int(r[0]): {"id": r[0], "kind": r[1], "message": r[2], "drone": r[3]} for r in rows}
    journal.compare(stored)
    return verdict
