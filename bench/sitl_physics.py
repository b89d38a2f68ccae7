"""SITL physics cost: one vectorised 50 ms step of N flying vehicles (kinematics with gusts and
GPS noise, plus batteries), without any MAVLink I/O. Prints microseconds per step.

    .venv/bin/python bench/sitl_physics.py --vehicles 20 1000 --steps 2000
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sitl._battery import Batteries
from sitl._physics import Kinematics


def step_time(n: int, steps: int) -> float:
    k, b = Kinematics(n, seed=1), Batteries(n)
    k.airborne[:] = k.motors[:] = True
    k.pos[:, 2] = 20.0
    k.gust_sigma[:] = 1.0
    k.gps_sigma[:] = 0.5
    rng = np.random.default_rng(0)
    for i in range(n):
        north, east = rng.uniform(-500, 500, 2)
        k.fly_to(i, float(north), float(east), 30.0, radius=2.0)
    t0 = time.perf_counter()
    for _ in range(steps):
        k.step(0.05)
        b.step(0.05, airborne=k.airborne, motors=k.motors, powered=k.motors, vel=k.vel, wind=k.wind)
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[20, 1000])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    for n in args.vehicles:
        t = statistics.median(step_time(n, args.steps) for _ in range(args.runs))
        print(
            f"{n:5d} flying vehicles: {t * 1e6:7.0f} us per step "
            f"({t * 20 * 100:.2f} % of a core at x1, 20 steps/s)"
        )


if __name__ == "__main__":
    main()
