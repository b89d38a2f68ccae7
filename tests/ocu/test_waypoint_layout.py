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
from ocu.planning.waypoint_table import Place, agent_parameters, table_of, waypoint_table
from ocu.safety.route import Routes

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@settings(max_examples=25, deadline=None)
@given(k=st.integers(3, 6), m=st.integers(2, 4), cells=st.integers(1, 4))
def test_every_seq_means_the_same_to_the_ocu_and_to_each_agent(k: int, m: int, cells: int) -> None:
    """One cell or many: each drone's table is its own cell's (2n + k + 1 items), and every
    seq of it means the same to the OCU's decoding, its routes and the drone's agent."""
    cfg = load_mission(EXAMPLE).model_copy(update={"k": k, "n": k * m})
    if cells > 1:
        cfg = load_mission(
            None,
            cfg.model_dump(mode="json")
            | {"cells": {"drones": cells * k, "radius_m": 60.0},
               "area": {"center": {"lat": 40.02, "lon": -74.0}, "radius_m": 1500.0}},
        )  # fmt: skip
    plan = build_plan(cfg)
    assert len(plan.cells) == cells
    for cell in plan.cells:
        table = waypoint_table(plan, cell.index)
        assert [it.seq for it in table.items] == list(range(len(table)))
        assert len(table) == 2 * cell.n + cell.k + 1  # this cell's, not the swarm's
        routes = Routes.of(plan, cell.index)
        assert len(routes.seq_points) == len(table)
        for g in range(cell.first_drone, cell.first_drone + cell.k):
            p = agent_parameters(plan, g)
            lay = Layout(p["SWARM_ID"], p["SWARM_K"], p["SWARM_N"], vbase=p["SWARM_VBASE"],
                         vtotal=p["SWARM_VTOTAL"], dbase=p["SWARM_DBASE"])  # fmt: skip
            assert lay.problem() is None and lay.min_count == len(table)
            assert table_of(plan, g) == table
            assert table.where(lay.pad_seq) == Place(cell.index, None, None, g)
            assert table.items[lay.pad_seq].name == f"pad {g}"
            assert np.allclose(routes.seq_points[lay.pad_seq][:2], plan.pads[g][:2])
            for j in range(cell.n):
                assert table.where(lay.low_seq(j)) == Place(cell.index, j, 1, None)
                assert table.where(lay.high_seq(j)) == Place(cell.index, j, 2, None)
                assert table.items[lay.high_seq(j)].alt == cell.high
                assert np.allclose(routes.seq_points[lay.low_seq(j)][:2], cell.xy[j])
        assert table.where(0) is None and table.where(len(table)) is None
    if cells > 1:  # each cell's table is its own: another CRC, so the monitor tells them apart
        assert len({waypoint_table(plan, c.index).crc for c in plan.cells}) == cells
