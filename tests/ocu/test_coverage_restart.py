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


def test_gaps_are_the_vehicles_mission_seconds_not_the_configured_speedup(
    tmp_path: Path,
) -> None:
    """A stand-in asked for x10 on a busy machine flies x5.6: the configured speedup made
    every gap on the page nearly twice what the drones flew. Gaps are the vehicles' own
    mission seconds (their clocks, as the mission clock reads them)."""
    from ocu.fleet.clock import MissionClock

    clock = MissionClock(10.0)
    for i in range(1600):  # a vehicle heard four times a second for 400 s, flying x5.6
        wall = 1000.0 + 0.25 * i
        clock.heard(1, 5.6 * (wall - 1000.0), wall)
    db = Database(tmp_path / "ocu.sqlite")
    cov = Coverage(db, [(0, 0)], time_scale=10.0, since=0.0, mission=clock.at)
    cov.visit(cell=0, vertex=0, level=1, drone=0, at=1100.0)
    cov.visit(cell=0, vertex=0, level=2, drone=3, at=1200.0)
    (v,) = cov.json(1250.0)
    assert abs(v["largest_gap_s"] - 560.0) < 0.02 * 560.0
    assert abs(v["since_s"] - 280.0) < 0.02 * 280.0
    db.close()
