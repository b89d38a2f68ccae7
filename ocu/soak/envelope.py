"""``ocu envelope``'s flights: the mission's legs flown through winds from calm to a limit.

One fault-free soak (:mod:`ocu.soak.harness`: sitl recording the truth, one agent per drone,
``ocu serve``, signed links) per wind speed, every airframe in exactly that steady wind from a
random direction of its own, with the gusts and GPS error asked for; each drone launched on its
own and flown for ``rounds`` rounds. The cross-track figures come from the recording against the
planned legs (:mod:`ocu.soak.corridor`), as the soak's do, and are written as an
:class:`~ocu.safety.envelope.Envelope`.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ocu.errors import OcuError
from ocu.safety.envelope import Envelope, WindRow
from ocu.soak.faults import FaultRates
from ocu.soak.harness import SoakOptions
from ocu.soak.report import run_soak

log = logging.getLogger("ocu.envelope")
NO_FAULTS = FaultRates(kills=0, link_cuts=0, lossy_links=0, ocu_kills=0, launch_window_s=30.0)


@dataclass(frozen=True)
class EnvelopeOptions:
    mission_path: Path
    workdir: Path
    out: Path
    winds: tuple[float, ...]
    gust_mps: float = 1.0
    gps_noise_m: float = 0.0
    rounds: float = 1.5  #: rounds each drone flies per wind speed (after its launch window)
    speedup: float = 20.0
    seed: int = 1


def wind_steps(limit: float, step: float) -> tuple[float, ...]:
    """0, step, 2 step, ... up to and including ``limit``."""
    if not (math.isfinite(limit) and math.isfinite(step)) or limit < 0 or step <= 0:
        raise OcuError(f"--wind-max must be >= 0 and --wind-step > 0, got {limit} and {step}")
    count = math.floor(limit / step + 1e-9)
    winds = [round(i * step, 3) for i in range(count + 1)]
    if winds[-1] < limit - 1e-9:
        winds.append(limit)
    return tuple(winds)


def fly_in_wind(
    mission_path: Path,
    workdir: Path,
    *,
    wind: float,
    gust: float,
    gps_noise: float,
    sim_s: float,
    speedup: float,
    seed: int,
    speed_spread: float = 0.15,
) -> dict[str, Any]:
    """One fault-free soak with every airframe in exactly ``wind`` (m/s, each from its own
    random direction); its report."""
    soak = SoakOptions(
        mission_path=mission_path, workdir=workdir, sim_s=sim_s, speedup=speedup, spares=0,
        launch="random",  # each drone within the launch window: every one flies its rounds
        seed=seed, rates=NO_FAULTS, battery_wh=(5000.0, 5000.0), wind_mps=wind, wind_fixed=True,
        gust_mps=gust, gps_noise_m=(gps_noise, gps_noise), speed_spread=speed_spread,
    )  # fmt: skip
    return run_soak(soak)


def measure(
    opts: EnvelopeOptions, *, round_s: float, said: Callable[[str], None] = log.info
) -> Envelope:
    """Fly every wind speed, write the envelope to ``opts.out`` and return it."""
    rows: list[WindRow] = []
    corridor = 0.0
    for i, wind in enumerate(opts.winds):
        workdir = opts.workdir / f"wind_{wind:g}"
        report = fly_in_wind(
            opts.mission_path, workdir, wind=wind, gust=opts.gust_mps,
            gps_noise=opts.gps_noise_m, sim_s=NO_FAULTS.launch_window_s + opts.rounds * round_s,
            speedup=opts.speedup, seed=opts.seed + i,
        )  # fmt: skip
        c = report["corridor"]
        corridor = float(c["corridor_m"])
        if not c["seconds_tracked"]:
            raise OcuError(f"no drone flew a planned leg at {wind:g} m/s: see {workdir}")
        row = WindRow(
            wind_mps=wind, p99_m=c["p99_cross_track_m"], p999_m=c["p999_cross_track_m"],
            max_m=c["max_cross_track_m"], fraction_outside=c["fraction_outside_corridor"],
            seconds_tracked=c["seconds_tracked"],
        )  # fmt: skip
        rows.append(row)
        said(
            f"wind {wind:g} m/s: max {row.max_m:.2f} m, p99.9 {row.p999_m:.2f} m, p99 "
            f"{row.p99_m:.2f} m over {row.seconds_tracked:.0f} s of legs"
        )
    env = Envelope(
        autopilot="sitl stand-in (ArduCopter-like position controller), firmware_rules agent",
        mission=str(opts.mission_path), gust_mps=opts.gust_mps, gps_noise_m=opts.gps_noise_m,
        corridor_flown_m=corridor, winds=tuple(rows),
    )  # fmt: skip
    opts.out.parent.mkdir(parents=True, exist_ok=True)
    opts.out.write_text(json.dumps(env.model_dump(mode="json"), indent=1) + "\n", "utf-8")
    return env
