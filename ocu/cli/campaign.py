"""``ocu campaign``: many soaks on Ray, and the distribution they measured."""

from __future__ import annotations

import logging
import signal
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from ocu.errors import OcuError

DEFAULT_CAMPAIGN = Path(__file__).resolve().parents[2] / "configs" / "campaign.toml"


def need_campaign_extra() -> None:
    """Ray, scipy (and the soak's httpx) are the campaign extra: say how to get them."""
    from importlib.util import find_spec

    # looked up, not imported: Ray reads its loopback switch at import (ocu.campaign.engine)
    missing = [m for m in ("ray", "scipy", "httpx") if find_spec(m) is None]
    if missing:
        raise OcuError(
            f"ocu campaign needs {', '.join(missing)}: pip install "
            "'circulant-swarm-ocu[campaign]' (or the whole repo with bash scripts/bootstrap)"
        )


def campaign_command(
    campaign: Annotated[
        Path, typer.Argument(help="campaign TOML: runs, seed, and the soak's ranges")
    ] = DEFAULT_CAMPAIGN,
    workdir: Annotated[Path, typer.Option(help="runs, report, plots, envelope")] = Path(
        "out/campaign"
    ),
    address: Annotated[
        str | None,
        typer.Option(
            help="a Ray cluster to run on (`ray start`'s address, or 'auto'); "
            "default: a local Ray on this machine"
        ),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(min=1, help="local Ray's CPUs (default: all of this machine)")
    ] = None,
    runs: Annotated[int | None, typer.Option(min=1, help="instead of the file's runs")] = None,
    dry_run: Annotated[
        bool, typer.Option(help="print each run's `ocu soak` command and fly nothing")
    ] = False,
) -> None:
    """Fly many `ocu soak` runs, each its own seed and conditions drawn from the file's ranges,
    on Ray; report the distribution of minimum separation and cross-track, the worst runs (with
    the command that replays each), the violation rate with its 95 % interval, PNG plots and a
    corridor envelope. Exits 1 when a run violated or could not be flown, 2 on bad input."""
    from dataclasses import replace

    from ocu.campaign.spec import load_campaign
    from ocu.cli.soak import flies_a_round
    from ocu.config import load_mission
    from ocu.planning.plan import build_plan

    spec = load_campaign(campaign)
    if address is not None and workers is not None:
        raise OcuError("--workers sizes the local Ray: give it or --address, not both")
    if runs is not None:
        spec = replace(spec, runs=runs)
    mission = load_mission(spec.mission)
    plan = build_plan(mission)  # a mission that cannot fly is said before anything starts
    b = spec.ranges.battery_wh or (0.85 * mission.airframe.battery_wh,)
    flies_a_round(plan, b[0])
    if dry_run:
        for i in range(spec.runs):
            typer.echo(f"run {i}: {spec.draw(i).replay()}")
        return
    need_campaign_extra()
    from ocu.campaign.engine import fly_campaign
    from ocu.campaign.envelope import campaign_envelope, write_envelope
    from ocu.campaign.plots import plot_campaign
    from ocu.campaign.report import Certificate, build_report, render, write

    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(message)s")

    def _terminate(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _terminate)  # Ray (embedded) and every soak end with us
    workdir.mkdir(parents=True, exist_ok=True)
    results = fly_campaign(spec, workdir, address=address, workers=workers, said=typer.echo)
    report = build_report(spec, results, Certificate.of(spec))
    report["plots"] = [str(p) for p in plot_campaign(report, workdir)]
    env = campaign_envelope(report)
    if env is not None:
        report["envelope"] = str(write_envelope(env, workdir / "envelope.json"))
    path = write(report, workdir)
    typer.echo(render(report))
    typer.echo(f"report: {path}")
    if not report["passed"]:
        raise typer.Exit(1)
