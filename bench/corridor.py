"""Cross-track flown by the agent on real ArduCopter SITL and on the stand-in, side by side.

    .venv/bin/python bench/corridor.py --wind 0 5 --gust 1              # both, configs/trio.toml
    .venv/bin/python bench/corridor.py --autopilot ardupilot --speedup 5

Per wind speed: the mission's drones (3 in configs/trio.toml) launched by ``ocu serve`` on the
plan's schedule, one round each, then STOP; cross-track of the *true* position (ArduCopter's
SIM_STATE, the stand-in's ``sitl --record``) against the planned leg each agent reported, by
the soak's own code (:mod:`ocu.soak.corridor`). ArduCopter flies with SIM_WIND_SPD / _DIR /
_TURB; the stand-in with the same wind speed and direction and gust sigma = SIM_WIND_TURB.
Also the time per round (agent logs: from leaving i^1 to the next decision at i^1).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
AGENT_ARGS = os.environ.get("CORRIDOR_AGENT_ARGS", "").split()
#: a battery that lasts the bench's round (SITL's default one would send the drones home at
#: their first decision), in the simulator and as the agent reads it
AP_PARAMS = {"SIM_BATT_CAP_AH": 30.0, "BATT_CAPACITY": 30000.0}
sys.path.insert(0, str(REPO))

from ocu import ardupilot  # noqa: E402
from ocu.config import load_mission  # noqa: E402
from ocu.planning.plan import build_plan  # noqa: E402
from ocu.planning.schedule import launch_schedule  # noqa: E402
from ocu.safety.route import Routes  # noqa: E402
from ocu.soak.corridor import cross_track, read_legs  # noqa: E402
from ocu.soak.envelope import fly_in_wind  # noqa: E402
from ocu.soak.service import ServiceProcess  # noqa: E402
from ocu.soak.truth import Truth, load_truth  # noqa: E402


def _events(path: Path) -> list[dict[str, Any]]:
    out = []
    if path.exists():
        for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
    return out


def _wait(what: str, check: Any, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if check():
            return
        time.sleep(0.2)
    raise SystemExit(f"timed out after {timeout:.0f} s waiting for {what}")


def round_times(logs: list[Path], truth: Truth) -> list[float]:
    """Simulated seconds from each decision at i^1 to the next (one round each)."""
    out = []
    for log in logs:
        ts = [e["t"] for e in _events(log) if e.get("event") == "decision"]
        sim = truth.sim_at_wall(np.array(ts, dtype=float)) if ts else np.zeros(0)
        out += [float(b - a) for a, b in itertools.pairwise(sim)]
    return out


def fly_ardupilot(config: Path, wind: float, wind_dir: float, gust: float, speedup: float,
                  work: Path, extra: dict[str, float]) -> dict[str, Any]:  # fmt: skip
    plan = build_plan(load_mission(config))
    k = plan.drones
    pads = plan.pads_geodetic()
    homes = [(float(pads[g][0]), float(pads[g][1])) for g in range(k)]
    params = {**AP_PARAMS, "SIM_WIND_SPD": wind, "SIM_WIND_DIR": wind_dir, "SIM_WIND_TURB": gust}
    params.update(extra)
    inst = ardupilot.start_instances(homes, work, speedup=speedup, params=params)
    procs: list[subprocess.Popen[bytes]] = []
    rec = None
    ocu = None
    try:
        # ArduCopter opens SERIAL1/2 only once a client is on SERIAL0: the OCU connects first
        service = work / "mission.toml"
        service.write_text(
            config.read_text(encoding="utf-8")
            + f"\n[service]\ntime_scale = {speedup}\npersistent = false\nlost_after_s = 10.0\n",
            encoding="utf-8",
        )
        ocu = ServiceProcess(service, work / "ocu.sqlite", mavlink=[i.url(0) for i in inst])
        ocu.start(timeout=60)
        heard = lambda: len(httpx.get(ocu.url + "/api/drones").json()["airframes"]) >= k  # noqa: E731
        _wait("the OCU to hear every autopilot", heard, 60)
        rec = ardupilot.Recorder(inst, work / "truth.f8", speedup=speedup).start()
        logs = [work / f"agent_{i.sysid}.flight.jsonl" for i in inst]
        for g, i in enumerate(inst):
            out = (work / f"agent_{i.sysid}.log").open("wb")
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "firmware_rules", "--autopilot", i.url(1), "--id", str(g),
                 "--log", str(logs[g]), *AGENT_ARGS], stdout=out, stderr=subprocess.STDOUT,
            ))  # fmt: skip
        _wait("every EKF to use GPS", lambda: len(rec.ekf_ready) == k, 120)
        r = httpx.post(ocu.url + "/api/commands/launch", json={}, headers=ocu.auth(), timeout=30)
        r.raise_for_status()
        decided = lambda n: all(  # noqa: E731
            sum(1 for e in _events(p) if e.get("event") == "decision") >= n for p in logs
        )
        _wait("every drone on its first round", lambda: decided(1), 600 / speedup + 120)
        httpx.post(ocu.url + "/api/commands/stop", json={}, headers=ocu.auth(), timeout=30)
        landed = lambda: all(  # noqa: E731
            any(e.get("event") == "state" and e.get("state") == "landed" for e in _events(p))
            for p in logs
        )
        _wait("every drone landed after one round", landed, 900 / speedup + 120)
    finally:
        if rec is not None:
            rec.stop()
        if ocu is not None:
            ocu.stop()
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=10)
        ardupilot.stop_instances(inst)
    truth = load_truth(work / "truth.f8", plan.frame)
    legs = {i.sysid: read_legs(logs[g]) for g, i in enumerate(inst)}
    c = cross_track(truth, Routes.of(plan), legs, plan.config.corridor_m)
    d = c.as_dict()
    rounds = round_times(logs, truth)
    d["round_s"] = round(sum(rounds) / len(rounds), 1) if rounds else None
    return d


def fly_sitl(config: Path, wind: float, gust: float, speedup: float, work: Path) -> dict[str, Any]:
    plan = build_plan(load_mission(config))
    round_s = float(launch_schedule(plan).round_s.max())
    report = fly_in_wind(
        config, work, wind=wind, gust=gust, gps_noise=0.0, sim_s=60.0 + 1.5 * round_s,
        speedup=speedup, seed=1, speed_spread=0.0,
    )  # fmt: skip
    d = dict(report["corridor"])
    logs = sorted(work.glob("agent_*.flight.jsonl"))
    rounds = round_times(logs, load_truth(work / "truth.f8", plan.frame))
    d["round_s"] = round(sum(rounds) / len(rounds), 1) if rounds else None
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=REPO / "configs" / "trio.toml")
    ap.add_argument("--autopilot", choices=["both", "ardupilot", "sitl"], default="both")
    ap.add_argument("--wind", type=float, nargs="+", default=[0.0, 5.0])
    ap.add_argument("--wind-dir", type=float, default=90.0, help="ArduCopter's SIM_WIND_DIR")
    ap.add_argument("--gust", type=float, default=1.0, help="SIM_WIND_TURB / stand-in sigma")
    ap.add_argument("--speedup", type=float, default=5.0, help="ArduCopter's --speedup")
    ap.add_argument("--sitl-speedup", type=float, default=20.0)
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument(
        "--ap-param", action="append", default=[], metavar="NAME=VALUE",
        help="an ArduCopter parameter at boot, e.g. BARO_GND_TEMP=25",
    )  # fmt: skip
    a = ap.parse_args()
    base = a.workdir or Path(tempfile.mkdtemp(prefix="corridor-bench-"))
    rows = []
    for wind in a.wind:
        for which in ("ardupilot", "sitl"):
            if a.autopilot not in ("both", which):
                continue
            if which == "ardupilot" and ardupilot.binary() is None:
                print("no ArduCopter binary (ARDUPILOT_SITL): skipping it", file=sys.stderr)
                continue
            work = base / f"{which}_wind{wind:g}"
            work.mkdir(parents=True, exist_ok=True)
            t0 = time.monotonic()
            if which == "ardupilot":
                extra = {k: float(v) for k, v in (x.split("=", 1) for x in a.ap_param)}
                d = fly_ardupilot(a.config, wind, a.wind_dir, a.gust, a.speedup, work, extra)
            else:
                d = fly_sitl(a.config, wind, a.gust, a.sitl_speedup, work)
            rows.append((which, wind, d))
            outside = 100 * d["fraction_outside_corridor"]
            print(
                f"{which:9s} wind {wind:4.1f} m/s gust {a.gust:g}: max "
                f"{d['max_cross_track_m']:.2f} m  p99.9 {d['p999_cross_track_m']:.2f} m  p99 "
                f"{d['p99_cross_track_m']:.2f} m  outside {outside:.3f} % of "
                f"{d['seconds_tracked']:.0f} s  round {d['round_s']} s  "
                f"({time.monotonic() - t0:.0f} s wall; {work})",
                flush=True,
            )
    (base / "corridor-bench.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
