"""Benchmark: the live safety monitor (issue 6), position updates per second at k airborne drones.

    .venv/bin/python bench/monitor.py [--k 1000] [--n 2000] [--rounds 20] [--repeat 5]

The plan is the clearance benchmark's (k = 1000, n = 2000, radius 1 km, L = 20 m, H = 70 m).
Every drone sits at a random point of one of its own a1/a2 legs and moves along it 0.8 m per
update (8 m/s at 10 Hz), with up to 0.5 m of lateral noise; each round updates every drone once
in a random order. Figures (median over ``--repeat`` runs of ``--rounds`` rounds, after a
warm-up round that fills the grid):

- ``Monitor.update``: lat/lon -> ENU, spatial hash, pair distances, cross-track, alarms;
- ``Fleet.handle``: the same, fed pymavlink-decoded GLOBAL_POSITION_INT messages through the
  fleet and the service's :class:`~ocu.service.safety.SafetyWatch`, alarm events written to a
  SQLite event log (a temporary file). MAVLink system ids stop at 255, so the decoded
  messages are given keys 1..k in memory (the per-message work does not depend on the id).
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import Bus, PositionHeard
from ocu.fleet.fleet import Fleet
from ocu.planning.leg import LegKind
from ocu.planning.plan import Plan
from ocu.planning.waypoint_table import waypoint_table
from ocu.safety.monitor import Monitor
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.safety import SafetyWatch
from ocu.store import Database

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clearance import make_plan


def tracks(
    plan: Plan, rounds: int, seed: int
) -> tuple[np.ndarray[Any, Any], list[tuple[int, int]], np.ndarray[Any, Any]]:
    """(rounds, k, 3) lat/lon/alt per round and drone, each drone's leg seqs, update orders."""
    rng = np.random.default_rng(seed)
    legs, table = plan.legs, waypoint_table(plan)
    k = plan.drones
    circ = legs.indices(legs.circulation)
    enu = np.zeros((rounds, k, 3))
    seqs = []
    for g in range(k):
        leg = int(rng.choice(circ[legs.owner[circ] == g]))
        a, b = legs.p0[leg], legs.p1[leg]
        length = float(np.linalg.norm(b - a))
        t0 = rng.uniform(0.0, 1.0)
        t = np.clip(t0 + 0.8 * np.arange(rounds) / length, 0.0, 1.0)
        noise = rng.uniform(-0.5, 0.5, size=(rounds, 3))
        enu[:, g] = a + t[:, None] * (b - a) + noise
        tail, head = int(legs.vertex[leg]), int(legs.head[leg])
        if int(legs.kind[leg]) == LegKind.A1:
            seqs.append((table.low_seq(tail), table.high_seq(head)))
        else:
            seqs.append((table.high_seq(tail), table.low_seq(head)))
    ll = plan.frame.to_geodetic(enu.reshape(-1, 3)).reshape(rounds, k, 3)
    orders = np.array([rng.permutation(k) for _ in range(rounds)])
    return ll, seqs, orders


#: a round's updates are this far apart (mission s): 0.8 m a round is the plan's 8 m/s, so the
#: monitor's widening of a position one round old is what it is in flight
ROUND_S = 0.1


def run_monitor(plan: Plan, ll: Any, seqs: list[tuple[int, int]], orders: Any) -> float:
    mon = Monitor(plan)
    rows = [[(float(a), float(b), float(c)) for a, b, c in r] for r in ll]
    for g, (lat, lon, alt) in enumerate(rows[0]):  # warm-up: fill the grid
        mon.update(g, lat, lon, alt, leg_from=seqs[g][0], leg_to=seqs[g][1], leg_rule=2)
    count = 0
    start = time.perf_counter()
    for r in range(1, len(rows)):
        row = rows[r]
        for g in orders[r].tolist():
            lat, lon, alt = row[g]
            f, t = seqs[g]
            mon.update(g, lat, lon, alt, leg_from=f, leg_to=t, leg_rule=2, now=r * ROUND_S)
            count += 1
    return count / (time.perf_counter() - start)


def run_fleet(plan: Plan, ll: Any, seqs: list[tuple[int, int]], orders: Any) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        db = Database(Path(tmp) / "bench.sqlite")
        events = EventLog(db)
        bus = Bus()
        fleet = Fleet(lost_after_s=5.0, bus=bus)
        binds = Bindings(db, drones=plan.drones, configured={})  # drone g: airframe g + 1
        watch = SafetyWatch(plan, events, binds)
        bus.subscribe(PositionHeard, watch.on_position)  # as ocu.service.ocu wires it
        parser = mavlink.MAVLink(None)

        def decoded(g: int, m: Any) -> Any:
            # one MAVLink network holds 255 systems: encode as sysid g % 250 + 1, then give the
            # decoded message the drone's own key (what Fleet.handle reads)
            enc = mavlink.MAVLink(None, srcSystem=g % 250 + 1, srcComponent=1)
            out = parser.decode(bytearray(m.pack(enc)))
            out._header.srcSystem = g + 1
            return out

        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        for g in range(plan.drones):
            for m in (
                mavlink.MAVLink_heartbeat_message(2, 3, armed, 4, 4, 3),
                mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_IN_AIR),
            ):
                fleet.handle(decoded(g, m))
            af = fleet.get(g + 1)
            assert af is not None
            af.agent.leg_from, af.agent.leg_to, af.agent.leg_rule = seqs[g][0], seqs[g][1], 2
        msgs = []
        for r in range(len(ll)):
            row = []
            for g in orders[r].tolist():
                lat, lon, alt = ll[r, g]
                m = mavlink.MAVLink_global_position_int_message(
                    r, int(lat * 1e7), int(lon * 1e7), 0, int(alt * 1e3), 800, 0, 0, 9000
                )
                row.append(decoded(g, m))
            msgs.append(row)
        for m in msgs[0]:
            fleet.handle(m)
        count = 0
        start = time.perf_counter()
        for row in msgs[1:]:
            for m in row:
                fleet.handle(m)
                count += 1
        rate = count / (time.perf_counter() - start)
        transitions = len([e for e in events.recent(limit=100_000) if e.kind == "separation"])
        db.close()
        return rate, transitions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=1000)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--separation", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    logging.getLogger("ocu").setLevel(logging.ERROR)  # alarm events are logged as warnings
    plan = make_plan(args.k, args.n, separation_m=args.separation)
    mon_rates, fleet_rates, info = [], [], []
    for rep in range(args.repeat):
        ll, seqs, orders = tracks(plan, args.rounds + 1, seed=rep)
        mon_rates.append(run_monitor(plan, ll, seqs, orders))
        rate, transitions = run_fleet(plan, ll, seqs, orders)
        fleet_rates.append(rate)
        info.append(transitions)
    probe = Monitor(plan)
    ll, seqs, orders = tracks(plan, 2, seed=0)
    for g in range(plan.drones):
        lat, lon, alt = (float(x) for x in ll[1, g])
        probe.update(g, lat, lon, alt, leg_from=seqs[g][0], leg_to=seqs[g][1])
    near = len(probe.pairs())
    pts = np.array([probe.position(g) for g in range(plan.drones)])
    start = time.perf_counter()
    for g in range(plan.drones):  # reference: one update's distances to every other drone
        d = np.linalg.norm(pts - pts[g], axis=1)
        d[g] = np.inf
        _ = np.flatnonzero(d < args.separation)
    brute = plan.drones / (time.perf_counter() - start)
    print(
        f"k = {plan.drones} airborne drones, n = {args.n}, separation {args.separation:g} m "
        f"(grid cell {probe.cell_m:.1f} m, watch {probe.reach_m:g} m), {args.rounds} rounds x "
        f"{args.repeat} runs"
    )
    print(f"pairs within reach (mean per drone): {2 * near / plan.drones:.2f}")
    print(f"projection error (vs pymap3d, measured): {probe.projection.max_error_m:.2e} m")
    print(
        f"Monitor.update: median {statistics.median(mon_rates):,.0f} updates/s "
        f"({1e6 / statistics.median(mon_rates):.1f} us each; runs "
        + ", ".join(f"{r:,.0f}" for r in mon_rates)
        + ")"
    )
    print(
        f"Fleet.handle(GLOBAL_POSITION_INT) + SafetyWatch + events: median "
        f"{statistics.median(fleet_rates):,.0f} messages/s "
        f"({1e6 / statistics.median(fleet_rates):.1f} us each; separation events per run "
        + ", ".join(str(t) for t in info)
        + ")"
    )
    print(f"reference, brute force O(k) distances per update (numpy): {brute:,.0f} updates/s")


if __name__ == "__main__":
    main()
