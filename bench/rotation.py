"""Benchmark: the recharge rotation's stagger (issue 16) on a large swarm, every drone flying.

    .venv/bin/python bench/rotation.py [--config configs/cells1000.toml] [--repeat 50]

The OCU runs ``RechargePolicy.stagger`` once a wall second (``STAGGER_EVERY_S``; at a speedup of
x it runs x times a wall second): every drone's departure forecast from its agent's energy
figures, the cell's rotation pattern, early landings where neighbours would be away together,
and the coverage forecast. Here every drone of the plan is on its cycle, its last i^1 pass
spread over the round and its energy figures drawn so that departures fall over the next few
rounds (some neighbours together, so the stagger has work). The parts are the service's own
(database, plan book, bindings, fleet, launch queue) on a simulated clock; no radio, nothing is
sent: the early landings the stagger decides are recorded, not flown.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import Executor, Future
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np

from firmware_rules import AgentState
from ocu.bus import Bus
from ocu.config import load_mission
from ocu.fleet.airframe import Airframe
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.service.agents import AgentLink
from ocu.service.bindings import Bindings
from ocu.service.drones import Drones
from ocu.service.events import EventLog
from ocu.service.launch_queue import LaunchQueue
from ocu.service.launch_site import LaunchSite
from ocu.service.maintenance import Recharger
from ocu.service.phases import Pass
from ocu.service.planbook import PlanBook
from ocu.service.recharge import RechargePolicy
from ocu.store import Database

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_800_000_000.0


class Nothing(Executor):
    """Runs nothing (the stagger's STOPs would go to the radio): counts what it was given."""

    def __init__(self) -> None:
        self.calls = 0

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Future[Any]:
        self.calls += 1
        done: Future[Any] = Future()
        done.set_result(None)
        return done


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "cells1000.toml")
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--seed", type=int, default=16)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    now = [T0]

    def clock() -> float:
        return now[0]

    with TemporaryDirectory() as tmp:
        db = Database(Path(tmp) / "bench.sqlite")
        events = EventLog(db)
        planbook = PlanBook(db, events, load_mission(args.config), bus=Bus())
        mission = planbook.mission
        plan = mission.plan
        bindings = Bindings(db, drones=plan.drones, configured={})
        fleet = Fleet(lost_after_s=1e9, clock=clock)
        hub = LinkHub(["memory:bench"])
        pool = Nothing()
        agents = AgentLink(
            hub=hub, fleet=fleet, planbook=planbook, db=db, events=events, bindings=bindings,
            pool=pool,  # type: ignore[arg-type]
        )  # fmt: skip
        site = LaunchSite(fleet=fleet, planbook=planbook)
        drones = Drones(fleet, bindings)
        queue = LaunchQueue(
            db=db, events=events, planbook=planbook, bindings=bindings, drones=drones,
            agents=agents, site=site, pool=pool, clock=clock,
        )  # fmt: skip
        policy = RechargePolicy(
            queue=queue, bindings=bindings, planbook=planbook, db=db, events=events, site=site,
            recharger=Recharger(), pool=pool, persistent=True, fleet=fleet, agents=agents,
        )  # fmt: skip
        db.set_meta("epoch", str(T0))
        now[0] = T0 + 3600.0
        pads = plan.pads_geodetic()
        wall = time.time()
        for d, s in bindings.items():
            af = fleet.airframes.setdefault(s, Airframe(sysid=s, first_seen=clock()))
            af.lat, af.lon, af.alt_rel_m, af.gps_fix = float(pads[d, 0]), float(pads[d, 1]), 30.0, 3
            af.last_seen, af.armed, af.battery_pct = clock(), True, 60
            a = af.agent
            a.state, a.last_seen, a.rounds = AgentState.FLYING, wall, 3
            cost = float(rng.uniform(0.12, 0.18))
            a.energy_round, a.energy_need = cost, 0.35
            a.energy_left = 0.35 + cost * float(rng.uniform(0.2, 4.0))  # leaves in 0-4 rounds
            period = float(mission.schedule.round_s[d])
            queue.phases.passes[d] = Pass(clock() - float(rng.uniform(0, period)), period, 20)
        times, cpu = [], []
        for _ in range(args.repeat):
            t, c = time.perf_counter(), time.thread_time()
            policy.stagger(clock())
            times.append(time.perf_counter() - t)
            cpu.append(time.thread_time() - c)
            now[0] += 1.0
        hub.close()
        db.close()
    ms = sorted(1000 * x for x in times)
    print(json.dumps({
        "config": str(args.config.relative_to(ROOT) if args.config.is_relative_to(ROOT)
                      else args.config),
        "drones": plan.drones, "cells": len(plan.cells), "repeat": args.repeat,
        "stagger_ms_median": round(statistics.median(ms), 2),
        "stagger_ms_p90": round(ms[int(0.9 * (len(ms) - 1))], 2),
        "stagger_cpu_ms_median": round(1000 * statistics.median(cpu), 2),
        "stagger_ms_first": round(1000 * times[0], 2),
        "early_landings_decided": len(policy.told),
        "core_share_at_x1": round(statistics.median(ms) / 1000.0, 4),
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
