"""The waypoint-table layout is written once (``firmware_rules.Layout``): the table the OCU
builds, the SWARM_* parameters it gives each agent, its decoding of a reached seq and the
safety monitor's routes all agree with the agent's own arithmetic."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_rules import Layout
from ocu.config import load_mission
from ocu.planning.plan import build_plan
from ocu.planning.waypoint_table import Place, agent_parameters, waypoint_table
from ocu.safety.route import Routes

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@settings(max_examples=25, deadline=None)
@given(k=st.integers(3, 6), m=st.integers(2, 4))
def test_every_seq_means_the_same_to_the_ocu_and_to_each_agent(k: int, m: int) -> None:
    cfg = load_mission(EXAMPLE).model_copy(update={"k": k, "n": k * m})
    plan = build_plan(cfg)
    table = waypoint_table(plan)
    assert [it.seq for it in table.items] == list(range(len(table)))
    routes = Routes.of(plan)
    assert len(routes.seq_points) == len(table)
    (cell,) = plan.cells
    for g in range(plan.drones):
        p = agent_parameters(plan, g)
        lay = Layout(p["SWARM_ID"], p["SWARM_K"], p["SWARM_N"], vbase=p["SWARM_VBASE"],
                     vtotal=p["SWARM_VTOTAL"], dbase=p["SWARM_DBASE"])  # fmt: skip
        assert lay.min_count <= len(table)
        assert table.where(lay.pad_seq) == Place(None, None, None, g)
        assert table.items[lay.pad_seq].name == f"pad {g}"
        for j in range(cell.n):
            assert table.where(lay.low_seq(j)) == Place(0, j, 1, None)
            assert table.where(lay.high_seq(j)) == Place(0, j, 2, None)
            assert table.items[lay.high_seq(j)].alt == cell.high
            assert np.allclose(routes.seq_points[lay.low_seq(j)][:2], cell.xy[j])
    assert table.where(0) is None and table.where(len(table)) is None
