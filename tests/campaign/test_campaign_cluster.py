"""The same campaign file on a Ray cluster started by hand with `ray start`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray")

from ocu.campaign.cluster import LocalCluster
from ocu.campaign.spec import load_campaign
from ocu.soak.service import free_tcp_port

ROOT = Path(__file__).resolve().parents[2]
OCU = str(Path(sys.executable).parent / "ocu")


def test_a_cluster_started_with_ray_start_serves_the_campaign_unchanged(tmp_path: Path) -> None:
    spec = tmp_path / "campaign.toml"
    spec.write_text(
        f'[campaign]\nmission = "{ROOT / "configs" / "example.toml"}"\nruns = 2\nseed = 9\n'
        "[soak]\nminutes = 3\nspeedup = 20\nwind = [0.0, 5.0]\nkills = 0\nocu_kills = 0\n"
        'link_cuts = 0\nlossy_links = 0\nlaunch = "random"\n',
        encoding="utf-8",
    )
    with LocalCluster(free_tcp_port(), cpus=2, log=tmp_path / "ray.log") as cluster:
        done = subprocess.run(
            [OCU, "campaign", str(spec), "--workdir", str(tmp_path / "out"),
             "--address", cluster.address],
            capture_output=True, text=True, timeout=900,
        )  # fmt: skip
        assert cluster.proc is not None and cluster.proc.poll() is None  # the cluster stays up
        # without --address the campaign runs on a Ray of its own, even beside a running cluster
        alone = subprocess.run(
            [OCU, "campaign", str(spec), "--runs", "1", "--workdir", str(tmp_path / "alone")],
            capture_output=True, text=True, timeout=900,
        )  # fmt: skip
        assert alone.returncode == 0, alone.stdout[-3000:] + alone.stderr[-2000:]
        engine = json.loads((tmp_path / "alone" / "campaign-report.json").read_text())
        assert engine["campaign"]["engine"].startswith("local Ray")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    report = json.loads((tmp_path / "out" / "campaign-report.json").read_text())
    assert report["campaign"]["engine"].startswith("Ray ")
    assert f"cluster at {cluster.address} (1 nodes, 2 CPUs)" in report["campaign"]["engine"]
    assert report["runs"]["measured"] == 2 and report["campaign"]["runs_at_once"] == 2
    drawn = load_campaign(spec)
    assert [r["seed"] for r in report["runs_detail"]] == [drawn.draw(i).seed for i in range(2)]
