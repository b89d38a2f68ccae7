"""``ocu soak``: fly the whole stand-in system with faults, faster than real time, and report."""

from __future__ import annotations

import logging
import math
import signal
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from ocu.errors import OcuError

DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


def need_soak_extra(command: str) -> None:
    """The soak harness drives ``ocu serve`` over HTTP with httpx, which the operator's install
    (the service alone) does not carry: say how to get it rather than fail with a traceback."""
    try:
        import httpx  # noqa: F401
    except ModuleNotFoundError:
        raise OcuError(
            f"{command} needs the soak extra (httpx): pip install 'circulant-swarm-ocu[soak]' "
            "(or the whole repo with bash scripts/bootstrap)"
        ) from None


def soak_command(
    config: Annotated[Path, typer.Option("--config", "-c", help="mission TOML")] = DEFAULT_CONFIG,
    workdir: Annotated[Path, typer.Option(help="recording, logs, database, report")] = Path(
        "out/soak"
    ),
    minutes: Annotated[float, typer.Option(help="simulated minutes to fly")] = 20.0,
    speedup: Annotated[float, typer.Option(help="simulated seconds per second")] = 20.0,
    spares: Annotated[int, typer.Option(help="spare airframes (one per kill)")] = 1,
    seed: Annotated[int, typer.Option(help="seed of the airframes, noise and fault plan")] = 1,
    kills: Annotated[int, typer.Option(help="airframes killed in the air")] = 1,
    link_cuts: Annotated[int, typer.Option(help="ground links cut for a while")] = 2,
    lossy_links: Annotated[int, typer.Option(help="ground links dropping --loss %")] = 2,
    loss: Annotated[float, typer.Option(help="packet loss of a lossy link, percent")] = 30.0,
    ocu_kills: Annotated[int, typer.Option(help="times `ocu serve` is SIGKILLed")] = 1,
    battery_wh: Annotated[
        tuple[float, float], typer.Option(help="airframe batteries, uniform in MIN MAX Wh")
    ] = (60.0, 110.0),
    wind: Annotated[float, typer.Option(help="steady wind up to this speed, m/s")] = 5.0,
    signing: Annotated[bool, typer.Option(help="MAVLink 2 signing on every link")] = True,
    gust: Annotated[float, typer.Option(help="gusts, 1-sigma m/s")] = 1.0,
    gps_noise: Annotated[
        tuple[float, float], typer.Option(help="GPS error, 1-sigma m, uniform in MIN MAX")
    ] = (0.1, 0.3),
) -> None:
    """Fly sitl + agents + `ocu serve` with random launches and faults; report from the recording.

    Exits 1 when a criterion fails (separation, corridor, coverage after a loss, commands or
    data lost, recovery after a SIGKILL over 5 s), 2 on bad input."""
    numbers = [minutes, speedup, loss, wind, gust, *gps_noise, *battery_wh]
    if not all(math.isfinite(x) for x in numbers):
        raise OcuError("every figure must be a finite number (no nan or inf)")
    if minutes <= 0 or speedup <= 0:
        raise OcuError("--minutes and --speedup must be positive")
    if not 0 <= loss <= 100:
        raise OcuError(f"--loss is a percentage within 0..100, got {loss}")
    if min(kills, link_cuts, lossy_links, ocu_kills, spares) < 0:
        raise OcuError("counts of faults and spares cannot be negative")
    if min(wind, gust, *gps_noise) < 0 or gps_noise[0] > gps_noise[1]:
        raise OcuError("--wind, --gust and --gps-noise cannot be negative (and MIN <= MAX)")
    if spares < kills:
        raise OcuError(
            f"--spares {spares} is fewer than --kills {kills}: every loss needs a spare to replace "
            "it (give --spares at least --kills)"
        )
    if not 0 < battery_wh[0] <= battery_wh[1]:
        raise OcuError(f"--battery-wh needs 0 < MIN <= MAX, got {battery_wh[0]} {battery_wh[1]}")
    need_soak_extra("ocu soak")  # imported below, so a plain install's `ocu` starts
    from ocu.soak.faults import FaultRates
    from ocu.soak.harness import SoakOptions
    from ocu.soak.report import render, run_soak

    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(message)s")
    opts = SoakOptions(
        mission_path=config, workdir=workdir, sim_s=minutes * 60.0, speedup=speedup,
        spares=spares, seed=seed, battery_wh=battery_wh, wind_mps=wind, gust_mps=gust,
        gps_noise_m=gps_noise, signing=signing,
        rates=FaultRates(kills=kills, link_cuts=link_cuts, lossy_links=lossy_links,
                         loss_percent=loss, ocu_kills=ocu_kills),
    )  # fmt: skip

    def _terminate(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _terminate)  # so run_soak ends every process it started
    report = run_soak(opts)
    typer.echo(render(report))
    typer.echo(f"report: {workdir / 'soak-report.json'}")
    if not report["passed"]:
        raise typer.Exit(1)
