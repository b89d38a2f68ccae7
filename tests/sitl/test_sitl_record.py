"""``--record``: the ground-truth recording soak tests compute their figures from."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from sitl_helpers import HOME, Gcs, M, fast_config, sitl_process

from sitl._record import COLUMNS

GUIDED = 4


def _rows(path: Path) -> np.ndarray:
    return np.fromfile(path, dtype="<f8").reshape(-1, len(COLUMNS))


def test_recording_holds_true_positions_on_simulated_time(tmp_path: Path) -> None:
    rec = tmp_path / "truth.f8"
    cfg = fast_config(tmp_path / "swarm.json")
    args = ["--vehicles", "2", "--home", HOME, "--base-port", "0", "--speedup", "10"]
    with sitl_process(
        *args, "--config", str(cfg), "--control-port", "0", "--record", str(rec),
        "--record-every", "0.5", vehicles=2,
    ) as sitl:  # fmt: skip
        gcs = Gcs(sitl.port(1))
        try:
            assert gcs.wait_ready(1) is not None
            assert gcs.set_mode(1, GUIDED) == M.MAV_RESULT_ACCEPTED
            assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert gcs.command(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 12.0) == 0
            deadline = time.monotonic() + 15
            while sitl.control(cmd="state", sysid=1)["relative_alt"] < 11.5:
                assert time.monotonic() < deadline, "vehicle 1 did not climb to 12 m"
                time.sleep(0.1)
            sitl.control(cmd="kill", sysid=2)
            time.sleep(0.5)
            truth = sitl.control(cmd="state", sysid=1)
        finally:
            gcs.close()
    rows = _rows(rec)
    col = {name: i for i, name in enumerate(COLUMNS)}
    assert len(rows) % 2 == 0 and len(rows) >= 20
    sims = rows[2::2, col["sim"]]  # the first sample is the first step's
    assert np.all(np.diff(sims) > 0.49) and np.all(np.diff(sims) < 0.51)  # every 0.5 s simulated
    assert set(rows[:, col["sysid"]].tolist()) == {1.0, 2.0}
    one = rows[rows[:, col["sysid"]] == 1]
    two = rows[rows[:, col["sysid"]] == 2]
    assert one[-1, col["airborne"]] == 1.0 and one[0, col["airborne"]] == 0.0
    # the last sample is the hovering vehicle's true position (it holds still at 12 m)
    assert abs(one[-1, col["lat"]] - truth["lat"]) < 1e-6
    assert abs(one[-1, col["lon"]] - truth["lon"]) < 1e-6
    assert abs(one[-1, col["alt"]] - truth["alt"]) < 0.5
    assert two[0, col["alive"]] == 1.0 and two[-1, col["alive"]] == 0.0
    # wall clock rises with simulated time at the speed-up (loosely: the machine may be busy)
    wall = one[:, col["wall"]]
    assert wall[-1] > wall[0] and (one[-1, col["sim"]] - one[0, col["sim"]]) > (wall[-1] - wall[0])


def test_bad_record_interval_is_refused(tmp_path: Path) -> None:
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "sitl", "--vehicles", "1", "--home", HOME, "--base-port", "0",
         "--record", str(tmp_path / "r.f8"), "--record-every", "0"],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert out.returncode == 2
    assert "record interval must be > 0" in out.stderr


def test_a_full_disk_ends_the_recording_not_the_swarm() -> None:
    import logging

    from sitl import Swarm

    with Swarm(vehicles=1, home=HOME, base_port=0, control_port=0, speedup=20,
               record="/dev/full") as swarm:  # fmt: skip
        logging.getLogger("sitl.record").setLevel(logging.CRITICAL)
        t0 = swarm.ping()["sim_time"]
        time.sleep(0.3)
        assert swarm.ping()["sim_time"] > t0  # still running
