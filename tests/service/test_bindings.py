"""The binding registry: one airframe per drone and one drone per airframe, looked up both
ways, replacements persisted across a restart and forgotten by a new plan."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ocu.errors import Conflict
from ocu.service.bindings import Bindings
from ocu.store import Database


def test_defaults_configured_and_a_replacement_that_survives_a_restart(tmp_path: Path) -> None:
    db = Database(tmp_path / "b.sqlite")
    b = Bindings(db, drones=4, configured={2: 40})
    assert b.as_dict() == {0: 1, 1: 2, 2: 40, 3: 4}
    assert b.drone_of(40) == 2 and b.drone_of(3) is None and b.who(9) == "airframe 9"
    assert b.bind(1, 7) == 2  # the airframe it had
    assert b.drone_of(7) == 1 and b.drone_of(2) is None and b.who(7) == "drone 1 (airframe 7)"
    with pytest.raises(Conflict, match="already flies drone 2"):
        b.bind(0, 40)
    with pytest.raises(Conflict, match="not in the plan"):
        b.bind(9, 50)
    db.close()
    db = Database(tmp_path / "b.sqlite")
    again = Bindings(db, drones=4, configured={2: 40})
    assert again.as_dict() == {0: 1, 1: 7, 2: 40, 3: 4}  # the replacement is remembered
    again.reset(3)  # a new plan: replacements forgotten
    assert again.as_dict() == {0: 1, 1: 2, 2: 40}
    db.close()
    assert Bindings(Database(tmp_path / "b.sqlite"), drones=3, configured={}).sysid_of(1) == 2


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(1, 12)), max_size=30))
def test_any_sequence_of_binds_keeps_a_one_to_one_map(
    tmp_path_factory: pytest.TempPathFactory, binds: list[tuple[int, int]]
) -> None:
    db = Database(tmp_path_factory.mktemp("b") / "b.sqlite")
    b = Bindings(db, drones=6, configured={})
    for drone, sysid in binds:
        try:
            b.bind(drone, sysid)
        except Conflict:
            assert b.drone_of(sysid) not in (None, drone)  # refused only for a taken airframe
    table = b.as_dict()
    assert len(set(table.values())) == len(table) == 6
    assert all(b.drone_of(s) == d and b.sysid_of(d) == s for d, s in table.items())
    db.close()
