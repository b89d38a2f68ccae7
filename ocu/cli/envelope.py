"""``ocu envelope``: measure the corridor a mission's flight really needs, per wind speed."""

from __future__ import annotations

import logging
import math
import signal
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from ocu.cli.soak import DEFAULT_CONFIG, need_soak_extra
from ocu.config import load_mission
from ocu.errors import OcuError
from ocu.planning.plan import build_plan
from ocu.planning.schedule import launch_schedule


def envelope_command(
    config: Annotated[Path, typer.Option("--config", "-c", help="mission TOML")] = DEFAULT_CONFIG,
    out: Annotated[Path, typer.Option(help="the envelope file to write")] = Path(
        "out/envelope.json"
    ),
    workdir: Annotated[Path, typer.Option(help="recordings and logs, one folder per wind")] = Path(
        "out/envelope"
    ),
    wind_max: Annotated[float, typer.Option(help="strongest steady wind to fly, m/s")] = 8.0,
    wind_step: Annotated[float, typer.Option(help="wind speeds from 0 in these steps, m/s")] = 2.0,
    gust: Annotated[float, typer.Option(help="gusts, 1-sigma m/s")] = 1.0,
    gps_noise: Annotated[float, typer.Option(help="GPS error of the airframes, 1-sigma m")] = 0.2,
    rounds: Annotated[float, typer.Option(help="rounds each drone flies per wind speed")] = 1.5,
    speedup: Annotated[float, typer.Option(help="simulated seconds per second")] = 20.0,
    seed: Annotated[int, typer.Option(help="seed of wind directions, gusts and noise")] = 1,
) -> None:
    """Fly the mission's legs on the stand-in through winds from 0 to --wind-max (gusts, GPS
    error) and write the cross-track envelope: p99, p99.9 and max per wind speed. Give the file
    to `ocu plan --envelope` or `[service] envelope` to hold every corridor to it."""
    need_soak_extra("ocu envelope")
    from ocu.soak.envelope import EnvelopeOptions, measure, wind_steps

    numbers = [wind_max, wind_step, gust, gps_noise, rounds, speedup]
    if not all(math.isfinite(x) for x in numbers):
        raise OcuError("every figure must be a finite number (no nan or inf)")
    if min(gust, gps_noise) < 0 or rounds <= 0 or speedup <= 0:
        raise OcuError("--gust and --gps-noise cannot be negative; --rounds, --speedup must be > 0")
    winds = wind_steps(wind_max, wind_step)
    mission = load_mission(config)
    round_s = float(launch_schedule(build_plan(mission)).round_s.max())
    opts = EnvelopeOptions(
        mission_path=config, workdir=workdir, out=out, winds=winds, gust_mps=gust,
        gps_noise_m=gps_noise, rounds=rounds, speedup=speedup, seed=seed,
    )  # fmt: skip
    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(message)s")

    def _terminate(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _terminate)  # so every soak ends the processes it started
    typer.echo(
        f"flying {mission.k} drones for {rounds:g} rounds at each of {len(winds)} wind speeds "
        f"({', '.join(f'{w:g}' for w in winds)} m/s), gusts {gust:g} m/s, GPS {gps_noise:g} m"
    )
    env = measure(opts, round_s=round_s, said=typer.echo)
    needed, row = env.required_corridor(env.max_wind_mps)
    typer.echo(
        f"wrote {out}: up to {env.max_wind_mps:g} m/s the flight needs a corridor of "
        f"{needed:.2f} m (at {row.wind_mps:g} m/s); the mission's is {mission.corridor_m:g} m"
    )
