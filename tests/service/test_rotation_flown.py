"""The recharge rotation flown (real sitl, agents and ``ocu serve`` at x20): a charged spare takes
a tired drone's ID and reaches i^1 at the drone's phase, the tired airframe goes to a charger
(the stand-in's crew) and becomes a spare; an airframe whose battery cannot fly one round is
refused once, with the figures, and never asked to launch again.

The defect it guards (issue 16): with 20-30 Wh batteries every drone landed "for energy", and
the OCU then asked it to launch every 25 s for 80 simulated minutes, each time answered
"battery too low to launch"."""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.planning.plan import build_plan
from ocu.planning.rotation import LATE_SHARE
from ocu.planning.schedule import launch_schedule
from ocu.planning.waypoint_table import waypoint_table
from ocu.soak.service import service_for
from tests.service.ocu_process import wait_for
from tests.service.test_demo_e2e import EXAMPLE, Stack

SPEEDUP = 20.0
CHARGE_S = 600.0  #: simulated seconds on the charger from empty to full
WEAK = 3  #: airframe 3 (drone 2) carries a battery that cannot fly one round
#: drones 0, 1, 3 fly ~3 rounds a sortie; spares 5 and 6 stand charged at the site
BATTERIES = [60.0, 60.0, 12.0, 60.0, 60.0, 60.0]


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Stack, Path]]:
    work = tmp_path_factory.mktemp("rotation")
    mission_file = work / "mission.toml"
    mission_file.write_text(
        EXAMPLE.read_text(encoding="utf-8")
        + f"\n[mission.airframe]\nbattery_wh = 60.0\ncharge_s = {CHARGE_S}\n",
        encoding="utf-8",
    )
    demo = DemoStack(
        mission=load_mission(mission_file), workdir=work, spares=2, speedup=SPEEDUP,
        per_vehicle=[{"battery_wh": b} for b in BATTERIES],
    ).start()  # fmt: skip
    ocu = service_for(demo, mission_file, work / "ocu.sqlite", lost_after_s=3.0)
    try:
        ocu.start()
        yield Stack(demo, ocu), work
    finally:
        ocu.stop()
        demo.stop()


def _events(stack: Stack) -> list[dict[str, Any]]:
    return list(stack.get("/api/events?after=0&limit=5000"))


def _kinds(stack: Stack, kind: str) -> list[dict[str, Any]]:
    return [e for e in _events(stack) if e["kind"] == kind]


def _arrivals(work: Path, sysid: int, seq: int) -> list[float]:
    """When (wall) airframe ``sysid``'s agent reached table seq ``seq``."""
    out = []
    path = work / f"agent_{sysid}.flight.jsonl"
    for line in path.read_text(encoding="utf-8").splitlines():
        rec = json.loads(line)
        if rec.get("event") == "arrived" and rec.get("seq") == seq:
            out.append(float(rec["t"]))
    return out


class SimClock:
    """Simulated time against the wall clock, sampled from sitl while the test runs: a busy
    machine slows the stand-in unevenly, so phases are judged on simulated time."""

    def __init__(self, stack: Stack) -> None:
        self._stack = stack
        self._wall: list[float] = []
        self._sim: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            t0 = time.time()
            reply = self._stack.control(cmd="ping")
            t1 = time.time()
            if reply.get("ok"):
                self._wall.append(0.5 * (t0 + t1))
                self._sim.append(float(reply["result"]["sim_time"]))

    def at(self, wall: float) -> float:
        assert self._wall and self._wall[0] <= wall <= self._wall[-1], "not sampled then"
        return float(np.interp(wall, self._wall, self._sim))

    def covers(self, wall: float) -> bool:
        """Sampled past ``wall`` (a busy machine delays the replies: np.interp would hold the
        last sample flat, and two passes seconds apart would read as one)."""
        return bool(self._wall) and self._wall[-1] > wall

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


def test_a_spare_takes_a_tired_drones_id_at_its_phase_and_a_weak_airframe_is_refused_once(
    flown: tuple[Stack, Path],
) -> None:
    stack, work = flown
    clock = SimClock(stack)
    wait_for("6 airframes", lambda: len(stack.get("/api/drones")["airframes"]) == 6, 20)
    assert stack.post("/api/commands/launch", {}).status_code == 200
    # the weak airframe flies out, turns home at i^1 and is refused once it is seen charged
    refused = wait_for("airframe 3 refused", lambda: _kinds(stack, "cannot_fly"), 90)
    assert [e["sysid"] for e in refused] == [WEAK], refused
    assert "cannot fly one round with the reserve" in refused[0]["message"]
    assert "%" in refused[0]["message"]  # with the figures: what a round needs, what it holds
    rot = stack.get("/api/rotation")
    assert str(WEAK) in rot["unfit"] and rot["unfit"][str(WEAK)]["need"] > 1.0

    # a charged spare took a tired drone's ID, and the tired airframe went to a charger
    def tired_swaps() -> list[dict[str, Any]]:  # a sortie that ended, not the weak airframe's
        return [e for e in _kinds(stack, "swap") if e["data"]["tired"] != WEAK]

    swap = wait_for("a swap", tired_swaps, 120)[0]
    drone, spare, tired = swap["drone"], swap["sysid"], swap["data"]["tired"]
    assert spare in (5, 6)
    wait_for(
        f"airframe {tired} on a charger",
        lambda: stack.control(cmd="state", sysid=tired)["result"]["battery"]["charging"],
        30,
    )
    # the spare reaches the drone's first waypoint i^1 at the phase the tired airframe would
    # have passed there had it flown on
    plan = build_plan(load_mission(work / "mission.toml"))
    home_seq = waypoint_table(plan).low_seq(drone)
    arrived = wait_for(f"spare {spare} at i^1", lambda: _arrivals(work, spare, home_seq), 90)
    wait_for("the simulated clock sampled past it", lambda: clock.covers(arrived[0]), 30)
    # every pass of the drone's ID at its i^1, whichever airframe flew it, on simulated time;
    # a round as flown: the shortest time between two passes of one airframe at its i^1 in the
    # cell (the model's, and a little more)
    table = waypoint_table(plan)
    homes = [table.low_seq(g) for g in range(plan.drones)]
    sysids = range(1, len(BATTERIES) + 1)
    upto = arrived[0]  # (sampled on the simulated clock until then)
    ids = sorted(clock.at(t) for a in sysids for t in _arrivals(work, a, home_seq) if t <= upto)
    flown = [
        clock.at(b) - clock.at(a) for seq in homes for x in sysids
        for a, b in itertools.pairwise(_arrivals(work, x, seq)) if b <= upto
    ]  # fmt: skip
    assert flown, ids
    round_s = min(flown)
    model = float(launch_schedule(plan).round_s[drone])
    assert model <= round_s < 1.5 * model, (round_s, model)
    came = clock.at(arrived[0])
    passes = [t for t in ids if t < came]
    assert passes
    rounds = (came - passes[-1]) / round_s
    # a round after the ID last passed (the tired airframe is on its pad by then), at the next
    # phase, not a round later. Timed on the vehicles' own clock (ocu.fleet.clock), this held
    # at 1.00-1.04 rounds idle and under two CPU hogs; on the wall clock a stand-in slowed
    # unevenly put the spare there 0.47-0.56 of a round after the ID's last pass. A little
    # less than a round when the ID's last launch reached i^1 behind its phase: the swap takes
    # that lag back (Phases.lag; 0.963 in CI beside a soak), by at most LATE_SHARE of a round
    assert 1.0 - LATE_SHARE <= rounds < 1.3, rounds

    # over the rest of the flight the weak airframe is never asked to launch again
    def turned_over() -> bool:
        return len(_kinds(stack, "swap")) + len(_kinds(stack, "relaunch")) >= 3

    wait_for("two more swaps or relaunches", turned_over, 120)
    after = refused[0]["id"]
    asked = [
        e for e in _events(stack)
        if e["id"] > after and e.get("sysid") == WEAK and e["kind"] in ("launch", "launch_failed")
    ]  # fmt: skip
    assert asked == [], asked
    assert len(_kinds(stack, "cannot_fly")) == 1
    clock.stop()
    advice = wait_for(
        "the advice", lambda: (a := stack.get("/api/rotation")["advice"]).get("words") and a, 60
    )
    assert "spare" in advice["words"] or "cannot fly" in advice["words"]
    rot = stack.get("/api/rotation")
    flying = [d for d in rot["drones"] if d["departs_in_s"] is not None]
    assert flying and all(math.isfinite(d["departs_in_s"]) for d in flying)
