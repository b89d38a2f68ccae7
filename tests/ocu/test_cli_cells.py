"""``ocu plan --drones``: a swarm of many cells planned, certified and covered from the command
line (issue 15), the advisor's choice printed and what limits it said; bad input refused."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from ocu.cli import app
from tests.ocu.test_cli_plan import run_ocu

#: 4 km across, 1 km north of the site: the issue's figure at a tenth of the swarm
AREA = ["--site", "40.0,-74.0", "--center", "40.02,-74.0", "--radius", "1000"]
CELLS = [*AREA, "--low", "25", "--high", "115", "--separation", "6", "--corridor", "2"]


def _plan(args: list[str], *, code: int = 0) -> dict[str, Any]:
    res = CliRunner().invoke(app, ["plan", *args, "--json"])
    assert res.exit_code == code, (res.exception, res.stdout[-400:])
    doc: dict[str, Any] = json.loads(res.stdout)
    return doc


def test_drones_alone_choose_cells_that_certify_and_cover() -> None:
    doc = _plan(["--drones", "100", *CELLS])
    tiling, advice = doc["tiling"], doc["cells_advice"]
    chosen = advice["chosen"]
    assert tiling["cells"] * chosen["k"] == doc["k"] == 100
    assert len(doc["cells"]) == tiling["cells"]
    assert {c["k"] for c in doc["cells"]} == {chosen["k"]}
    assert {c["radius_m"] for c in doc["cells"]} == {chosen["radius_m"]}
    assert doc["clearance"]["ok"] and doc["clearance"]["min_m"] >= 10.0
    assert doc["clearance"]["method"] == "cells"
    # every shape that would fit carries fewer drones per cell than the chosen one
    assert all(s["k"] <= chosen["k"] for s in advice["shapes"] if s["fits"])
    assert 0.0 < tiling["coverage"]["share"] <= 1.0 and tiling["coverage"]["distance_m"] == 100
    assert tiling["gap_m"] >= doc["clearance"]["requirement_m"]
    # first drones of each cell: cell c flies c*k .. c*k + k - 1, all swarm IDs once
    firsts = [c["first_drone"] for c in doc["cells"]]
    assert firsts == list(range(0, 100, chosen["k"]))
    assert len(doc["pads"]["positions"]) == 100


def test_given_cells_are_used_as_given_and_the_figures_are_the_plans() -> None:
    doc = _plan(["--drones", "40", "--k", "4", "--n", "12", "--cell-radius", "70", *CELLS,
                 "--coverage", "150"])  # fmt: skip
    assert "cells_advice" not in doc
    assert {(c["k"], c["n"], c["radius_m"]) for c in doc["cells"]} == {(4, 12, 70.0)}
    centres = np.array([[c["center"]["lat"], c["center"]["lon"]] for c in doc["cells"]])
    assert len({tuple(x) for x in centres.round(7)}) == 10  # ten distinct cells
    assert doc["tiling"]["coverage"]["distance_m"] == 150


def test_the_summary_and_advice_are_printed(tmp_path: Path) -> None:
    res = run_ocu(["plan", "--drones", "100", *CELLS, "--advise"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    words = " ".join(res.stdout.split())
    assert "cells like cell 0 (100 drones) on a hexagonal lattice" in words
    assert "of the area within 100 m of a vertex" in words
    assert "PASS: minimum clearance" in words
    assert "cells for 100 drones" in words and "each clears its legs by" in words


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--drones", "1000", "--k", "4", "--n", "8", "--cell-radius", "80"],
         "the area holds"),
        (["--drones", "102", "--k", "4", "--n", "8", "--cell-radius", "80"],
         "not a multiple of k = 4"),
        (["--drones", "100", "--pads", "site"], "pads.layout = 'radial'"),
        (["--drones", "100", "--k", "7"], "100 drones do not split into cells of 7"),
    ],
)  # fmt: skip
def test_what_cannot_be_tiled_exits_2_saying_why(
    tmp_path: Path, extra: list[str], needle: str
) -> None:
    res = run_ocu(["plan", *CELLS, *extra], cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert needle in " ".join(res.stderr.split())
    assert "Traceback" not in res.stderr
