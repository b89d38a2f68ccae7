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
WIND_MPS = 5.0  #: --wind's default (a campaign's envelope reads it for runs that leave it)
GUST_MPS = 1.0  #: --gust's default
GPS_NOISE_M = (0.1, 0.3)  #: --gps-noise's default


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
    spares: Annotated[
        int | None,
        typer.Option(
            help="spare airframes (default: the recharge advisor's count, at least one per kill)"
        ),
    ] = None,
    launch: Annotated[
        str,
        typer.Option(
            help="'schedule': launch-all on the plan's staggered schedule; "
            "'random': each drone alone at a random instant"
        ),
    ] = "schedule",
    seed: Annotated[int, typer.Option(help="seed of the airframes, noise and fault plan")] = 1,
    kills: Annotated[int, typer.Option(help="airframes killed in the air")] = 1,
    link_cuts: Annotated[int, typer.Option(help="ground links cut for a while")] = 2,
    lossy_links: Annotated[int, typer.Option(help="ground links dropping --loss %")] = 2,
    loss: Annotated[float, typer.Option(help="packet loss of a lossy link, percent")] = 30.0,
    ocu_kills: Annotated[int, typer.Option(help="times `ocu serve` is SIGKILLed")] = 1,
    battery_wh: Annotated[
        tuple[float, float] | None,
        typer.Option(
            help="airframe batteries, uniform in MIN MAX Wh (default: the mission's "
            "airframe.battery_wh, +-15 %)"
        ),
    ] = None,
    wind: Annotated[float, typer.Option(help="steady wind up to this speed, m/s")] = WIND_MPS,
    signing: Annotated[bool, typer.Option(help="MAVLink 2 signing on every link")] = True,
    rotation: Annotated[
        bool,
        typer.Option(
            help="the OCU's recharge rotation; --no-rotation: nobody told home early, a landed "
            "drone stays down (the launch schedule's whole-fleet figure)"
        ),
    ] = True,
    gust: Annotated[float, typer.Option(help="gusts, 1-sigma m/s")] = GUST_MPS,
    gps_noise: Annotated[
        tuple[float, float], typer.Option(help="GPS error, 1-sigma m, uniform in MIN MAX")
    ] = GPS_NOISE_M,
) -> None:
    """Fly sitl + agents + `ocu serve` with random launches and faults; report from the recording.

    Exits 1 when a criterion fails (separation, corridor, coverage after a loss, commands or
    data lost, recovery after a SIGKILL over 5 s), 2 on bad input."""
    need_soak_extra("ocu soak")  # imported below, so a plain install's `ocu` starts
    from ocu.config import load_mission
    from ocu.planning.plan import build_plan

    mission = load_mission(config)
    b = mission.airframe.battery_wh
    battery_wh = battery_wh or (round(0.85 * b, 1), round(1.15 * b, 1))
    numbers = [minutes, speedup, loss, wind, gust, *gps_noise, *battery_wh]
    if not all(math.isfinite(x) for x in numbers):
        raise OcuError("every figure must be a finite number (no nan or inf)")
    if minutes <= 0 or speedup <= 0:
        raise OcuError("--minutes and --speedup must be positive")
    if not 0 <= loss <= 100:
        raise OcuError(f"--loss is a percentage within 0..100, got {loss}")
    if launch not in ("schedule", "random"):
        raise OcuError(f"--launch is 'schedule' or 'random', got {launch!r}")
    if min(kills, link_cuts, lossy_links, ocu_kills, spares or 0) < 0:
        raise OcuError("counts of faults and spares cannot be negative")
    if min(wind, gust, *gps_noise) < 0 or gps_noise[0] > gps_noise[1]:
        raise OcuError("--wind, --gust and --gps-noise cannot be negative (and MIN <= MAX)")
    if spares is not None and spares < kills:
        raise OcuError(
            f"--spares {spares} is fewer than --kills {kills}: every loss needs a spare to replace "
            "it (give --spares at least --kills)"
        )
    if not 0 < battery_wh[0] <= battery_wh[1]:
        raise OcuError(f"--battery-wh needs 0 < MIN <= MAX, got {battery_wh[0]} {battery_wh[1]}")
    flies_a_round(build_plan(mission), battery_wh[0])
    from ocu.soak.faults import FaultRates
    from ocu.soak.harness import SoakOptions
    from ocu.soak.report import render, run_soak

    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(message)s")
    opts = SoakOptions(
        mission_path=config, workdir=workdir, sim_s=minutes * 60.0, speedup=speedup,
        spares=kills if spares is None else spares, seed=seed, launch=launch,
        battery_wh=battery_wh, wind_mps=wind, gust_mps=gust,
        gps_noise_m=gps_noise, signing=signing, rotation=rotation,
        rates=FaultRates(kills=kills, link_cuts=link_cuts, lossy_links=lossy_links,
                         loss_percent=loss, ocu_kills=ocu_kills),
    )  # fmt: skip

    def _terminate(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    if spares is None:
        from dataclasses import replace

        from ocu.soak.harness import Soak

        advice = Soak(opts).advice()
        opts = replace(opts, spares=(advice.advised or 0) + kills)
        typer.echo(
            f"recharge advisor: {advice.words()}; flying {opts.spares} spares "
            f"({advice.advised or 0} for the rotation, {kills} for the losses)"
        )
    signal.signal(signal.SIGTERM, _terminate)  # so run_soak ends every process it started
    report = run_soak(opts)
    typer.echo(render(report))
    typer.echo(f"report: {workdir / 'soak-report.json'}")
    if not report["passed"]:
        raise typer.Exit(1)


def flies_a_round(plan: object, battery_wh: float) -> None:
    """The smallest battery must fly one round with the reserve, or every airframe that gets it
    is refused at its first landing: said before anything starts."""
    from firmware_rules import EnergyPolicy
    from ocu.planning.endurance import shapes, sortie
    from ocu.planning.plan import Plan
    from ocu.planning.schedule import launch_schedule

    assert isinstance(plan, Plan)
    sch = launch_schedule(plan)
    af = plan.config.airframe
    worst = max(
        (sortie(shapes(plan, g, sch), battery_wh=battery_wh, power_w=af.power_w,
                climb_power_w=af.climb_power_w, climb_speed_mps=plan.config.climb_speed_mps)
         for g in range(plan.drones)),
        key=lambda x: x.launch_need,
    )  # fmt: skip
    if worst.rounds == 0:
        reserve = EnergyPolicy().reserve  # energy shares scale as 1 / capacity, it does not
        wh = math.ceil((worst.launch_need - reserve) * battery_wh / (1.0 - reserve) * 10) / 10
        raise OcuError(
            f"--battery-wh {battery_wh:g}: a {battery_wh:g} Wh airframe cannot fly one round of "
            f"{float(sch.round_s.max()):.0f} s with the reserve, as its agent costs it at "
            f"{af.power_w:g} W level and {af.climb_power_w:g} W climbing (the launch and a round "
            f"need {worst.launch_need:.0%} of its battery): give MIN of at least {wh:g} Wh, or "
            "a plan with a shorter round"
        )
