"""Cross-track of the sitl stand-in along fixed 3-D legs, the way it was measured on real
ArduCopter 4.5.5 SITL: one vehicle, legs (north, east, up from home)
(0,0,30) -> (200,50,110) -> (100,250,30) -> (0,0,110) -> (200,50,30) -> (100,250,110) -> (0,0,30).

``posvel``: a reference on the planned line is streamed at 10 Hz as position + velocity
targets (ArduCopter GUIDED posvel), on a time-parameterised trapezoid speed profile (at most
8 m/s horizontal and 2 m/s vertical, 1.2 m/s²) from rest at each corner to rest at the next;
the next leg starts once the vehicle is within 0.5 m of the corner. ``position``: one
position-only GUIDED target per leg (the autopilot's position control shapes its own way
there from its stopping point). ``auto``: one waypoint leg per leg, as AUTO (or GUIDED with
GUID_OPTIONS bit 6) flies it: an S-curve along the line from the stopping point.
Cross-track is the true distance from the planned line (corner to corner), split into
"corner" samples (within ``--corner`` metres of either end) and "mid" samples (the rest).
The vehicle flies with the autopilot's default limits (WPNAV_*), in simulated time.

    .venv/bin/python bench/sitl_tracking.py [--seeds 3] [--corner 15]
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from sitl._physics import Kinematics

LEGS = [(0, 0, 30), (200, 50, 110), (100, 250, 30), (0, 0, 110), (200, 50, 30),
        (100, 250, 110), (0, 0, 30)]  # fmt: skip
DT = 0.05
STREAM_EVERY = 2  # steps: 10 Hz
V_H, V_UP, V_DN, ACCEL = 8.0, 2.0, 2.0, 1.2
ARRIVE_M = 0.5


def trapezoid(length: float, cruise: float, accel: float, t: float) -> tuple[float, float]:
    """Distance and speed at time ``t`` of a rest-to-rest trapezoid over ``length``."""
    t_acc = cruise / accel
    if accel * t_acc * t_acc > length:  # triangle
        t_acc = math.sqrt(length / accel)
        cruise = accel * t_acc
    t_cruise = (length - accel * t_acc * t_acc) / cruise
    total = 2 * t_acc + t_cruise
    if t <= 0:
        return 0.0, 0.0
    if t < t_acc:
        return 0.5 * accel * t * t, accel * t
    if t < t_acc + t_cruise:
        return 0.5 * accel * t_acc * t_acc + cruise * (t - t_acc), cruise
    if t < total:
        left = total - t
        return length - 0.5 * accel * left * left, accel * left
    return length, 0.0


def leg_speed(unit: np.ndarray) -> float:
    """Largest speed along ``unit`` within the horizontal and vertical limits."""
    h = math.hypot(unit[0], unit[1])
    lim = V_H / h if h > 1e-9 else math.inf
    if abs(unit[2]) > 1e-9:
        lim = min(lim, (V_UP if unit[2] > 0 else V_DN) / abs(unit[2]))
    return lim


def fly(mode: str, wind: float, turb: float, seed: int, corner: float) -> list[dict[str, float]]:
    k = Kinematics(1, seed=seed)
    k.wind[0] = (0.0, -wind)  # from 90° (east): blowing west
    k.gust_sigma[0] = turb
    k.airborne[0] = k.motors[0] = True
    k.pos[0] = LEGS[0]
    k.hold(0)
    for _ in range(round(30 / DT)):  # hover: the integrators learn the wind
        k.step(DT)
    rows = []
    for a, b in itertools.pairwise(LEGS):
        pa, pb = np.array(a, float), np.array(b, float)
        leg = pb - pa
        length = float(np.linalg.norm(leg))
        unit = leg / length
        cruise = leg_speed(unit)
        mid, near = [], []
        t = 0.0
        if mode == "position":
            k.goto(0, *pb)
        elif mode == "auto":
            k.fly_to(0, *pb)
        for step in range(round(400 / DT)):
            if mode == "posvel" and step % STREAM_EVERY == 0:
                s, v = trapezoid(length, cruise, ACCEL, t)
                k.fly_posvel(0, pa + unit * s, unit * v)
            k.step(DT)
            t += DT
            p = k.pos[0]
            rel = p - pa
            along = float(np.dot(rel, unit))
            cross = float(np.linalg.norm(rel - along * unit))
            end_dist = min(float(np.linalg.norm(p - pa)), float(np.linalg.norm(p - pb)))
            (near if end_dist < corner else mid).append(cross)
            if np.linalg.norm(k.estimate(0) - pb) < ARRIVE_M:
                break
        rows.append(
            {
                "mid_max": max(mid, default=0.0),
                "mid_p99": float(np.percentile(mid, 99)) if mid else 0.0,
                "corner_max": max(near, default=0.0),
                "corner_p99": float(np.percentile(near, 99)) if near else 0.0,
                "time": t,
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--corner", type=float, default=15.0, help="corner zone radius (m)")
    ap.add_argument("--only", choices=["posvel", "position", "auto"], default=None)
    args = ap.parse_args()
    cases = [("posvel", 0.0, 0.0), ("posvel", 5.0, 0.0), ("posvel", 0.0, 1.0),
             ("posvel", 5.0, 1.0), ("position", 0.0, 0.0), ("position", 5.0, 1.0),
             ("auto", 0.0, 0.0), ("auto", 5.0, 1.0)]  # fmt: skip
    print(f"cross-track (m) per leg; corner zone {args.corner:.0f} m; worst of {args.seeds} seeds")
    for mode, wind, turb in cases:
        if args.only and mode != args.only:
            continue
        seeds = range(1, args.seeds + 1) if turb > 0 else [1]
        runs = [fly(mode, wind, turb, s, args.corner) for s in seeds]
        print(f"\n{mode:8s} wind {wind:.0f} m/s from 90°, SIM_WIND_TURB {turb:.0f}")
        print("  leg   mid max  mid p99  corner max  corner p99  time s")
        for j in range(len(LEGS) - 1):
            w = {key: max(r[j][key] for r in runs) for key in runs[0][j]}
            print(
                f"  {j + 1:3d}  {w['mid_max']:8.2f} {w['mid_p99']:8.2f} {w['corner_max']:11.2f}"
                f" {w['corner_p99']:11.2f} {w['time']:7.1f}"
            )
        allw = {key: max(r[j][key] for r in runs for j in range(len(r))) for key in runs[0][0]}
        print(
            f"  all  {allw['mid_max']:8.2f} {allw['mid_p99']:8.2f} {allw['corner_max']:11.2f}"
            f" {allw['corner_p99']:11.2f}"
        )


if __name__ == "__main__":
    main()
