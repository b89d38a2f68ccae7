"""Pushing the table after an edit: failures are alarms while the OCU runs, silence once it
stops (CI caught an edit's push emitting into the database its test had closed)."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from ocu.config import load_mission
from ocu.service.agents import AgentLink
from tests.service.test_launch_queue import EXAMPLE, Stand


@pytest.fixture
def link(tmp_path: Path) -> Iterator[tuple[Stand, AgentLink, ThreadPoolExecutor]]:
    stand = Stand(tmp_path / "q.sqlite", load_mission(EXAMPLE))
    stand.on_pads(agents=False)  # airframes heard, their agents never: every push fails fast
    pool = ThreadPoolExecutor(2)
    agents = AgentLink(
        hub=stand.hub, fleet=stand.fleet, planbook=stand.planbook, db=stand.db,
        events=stand.events, bindings=stand.bindings, pool=pool,
    )  # fmt: skip
    yield stand, agents, pool
    pool.shutdown()
    stand.close()


def _kinds(stand: Stand) -> list[str]:
    return [e.kind for e in stand.db.events(limit=100)]


def test_a_failed_push_is_an_alarm_while_the_ocu_runs(
    link: tuple[Stand, AgentLink, ThreadPoolExecutor],
) -> None:
    stand, agents, _ = link
    results = agents.push_table_to_all()
    assert results and all(r.startswith("failed") for r in results.values())
    kinds = _kinds(stand)
    assert kinds.count("push_failed") == len(results) and "table_pushed" in kinds


def test_a_push_running_when_the_ocu_stops_ends_quietly(
    link: tuple[Stand, AgentLink, ThreadPoolExecutor],
) -> None:
    stand, agents, pool = link
    agents.closed = True
    results = agents.push_table_to_all()
    assert results and all(r.startswith("stopped") for r in results.values())
    pool.shutdown()  # the service's pools shut down under it
    assert agents.push_table_to_all() == {}
    assert "push_failed" not in _kinds(stand) and "table_pushed" not in _kinds(stand)
