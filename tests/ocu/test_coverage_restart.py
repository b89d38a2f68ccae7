"""Coverage across an OCU restart: the outage is not reported as a gap nobody measured."""

from __future__ import annotations

from pathlib import Path

from ocu.fleet.coverage import Coverage
from ocu.store import Database


def test_first_visit_after_a_restart_starts_a_fresh_count(tmp_path: Path) -> None:
    db = Database(tmp_path / "ocu.sqlite")
    before = Coverage(db, [(0, 0)], since=0.0)
    before.visit(cell=0, vertex=0, level=1, drone=0, at=100.0)
    before.visit(cell=0, vertex=0, level=2, drone=3, at=160.0)
    assert before.vertices[(0, 0)].largest_gap_s == 60.0
    db.close()

    db = Database(tmp_path / "ocu.sqlite")  # restarted at t=500 after an outage
    after = Coverage(db, [(0, 0)], since=500.0)
    v = after.vertices[(0, 0)]
    assert v.largest_gap_s == 60.0 and v.last_at == 160.0  # the stored figures survive
    after.visit(cell=0, vertex=0, level=1, drone=0, at=510.0)
    assert v.largest_gap_s == 60.0  # 350 s of outage is not a measured gap
    after.visit(cell=0, vertex=0, level=2, drone=3, at=590.0)
    assert v.largest_gap_s == 80.0  # gaps seen since the restart count again
    db.close()
