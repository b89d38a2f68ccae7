"""The launch queue and the recharge policy on simulated time, with no service around them.

The queue is built from its real parts (database, plan book, bindings, fleet, agent link,
launch site) and a simulated clock; what it starts goes to a recording executor instead of the
radio, so each test asserts *when* and *which* launches the queue starts: on the plan's
schedule, never two drones with conflicting launch/landing legs on them at once, waiting for
an agent that is not heard yet, and resumed (shifted by the downtime) after a restart.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_rules import AgentState
from ocu.bus import Bus, PlanChanged
from ocu.config import MissionConfig, load_mission
from ocu.fleet.airframe import Airframe
from ocu.fleet.clock import WINDOW_S, MissionClock
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.planning.endurance import shapes, sortie
from ocu.planning.rotation import LATE_SHARE, departure_s
from ocu.safety.launch_path import launch_path
from ocu.service.agents import AgentLink
from ocu.service.bindings import Bindings
from ocu.service.drones import Drones
from ocu.service.events import EventLog
from ocu.service.launch_queue import (
    AGENT_WAIT_S,
    TAKEN_S,
    LaunchQueue,
    Scheduled,
    _due,
)
from ocu.service.launch_site import LaunchSite
from ocu.service.maintenance import Recharger
from ocu.service.operator import Operator
from ocu.service.phases import Pass, Phases
from ocu.service.planbook import PlanBook
from ocu.service.recharge import RechargePolicy
from ocu.store import Database

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
SOAK20 = EXAMPLE.with_name("soak20.toml")
T0 = 1_800_000_000.0  #: simulated wall clock at the start


class Recording(Executor):
    """An executor that runs nothing: it records what the queue started, and when."""

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.calls: list[tuple[float, str, tuple[Any, ...]]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        self.calls.append((self.clock(), getattr(fn, "__name__", "?"), args))
        done: Future[Any] = Future()
        done.set_result(None)
        return done

    def launches(self) -> list[tuple[float, int]]:
        return [(t, a[0].drone) for t, name, a in self.calls if name == "_launch"]


@dataclass
class Stand:
    """The queue's real parts on one database and a simulated clock."""

    db_path: Path
    mission: MissionConfig
    now: list[float] = field(default_factory=lambda: [T0])

    def __post_init__(self) -> None:
        self.db = Database(self.db_path)
        self.events = EventLog(self.db)
        self.planbook = PlanBook(self.db, self.events, self.mission, bus=Bus())
        plan = self.planbook.mission.plan
        self.bindings = Bindings(self.db, drones=plan.drones, configured={})
        self.fleet = Fleet(lost_after_s=1e9, clock=self.clock)
        self.hub = LinkHub(["memory:q"])  # no socket; never started, no peer: nothing is sent
        self.pool = Recording(self.clock)
        self.agents = AgentLink(
            hub=self.hub, fleet=self.fleet, planbook=self.planbook, db=self.db,
            events=self.events, bindings=self.bindings, pool=self.pool,  # type: ignore[arg-type]
        )  # fmt: skip
        self.site = LaunchSite(fleet=self.fleet, planbook=self.planbook)
        self.drones = Drones(self.fleet, self.bindings)
        self.queue = LaunchQueue(
            db=self.db, events=self.events, planbook=self.planbook, bindings=self.bindings,
            drones=self.drones, agents=self.agents, site=self.site, pool=self.pool,
            clock=self.clock,
        )  # fmt: skip
        self.operator = Operator(
            queue=self.queue, agents=self.agents, bindings=self.bindings, fleet=self.fleet,
            planbook=self.planbook, events=self.events, site=self.site, prep_pool=self.pool,
            cmd_pool=self.pool,
        )  # fmt: skip

    def clock(self) -> float:
        return self.now[0]

    def on_pads(self, *, agents: bool = True) -> None:
        """Every bound airframe heard, standing on its pad with a 3-D fix (agent: idle)."""
        pads = self.planbook.mission.plan.pads_geodetic()
        for d, s in self.bindings.items():
            af = self.fleet.airframes.setdefault(s, Airframe(sysid=s, first_seen=self.clock()))
            af.lat, af.lon, af.alt_rel_m, af.gps_fix = float(pads[d, 0]), float(pads[d, 1]), 0.0, 3
            af.last_seen = self.clock()
            if agents:
                self.heard(d, AgentState.IDLE)

    def heard(self, drone: int, state: AgentState) -> None:
        import time

        af = self.fleet.airframes[self.bindings.sysid_of(drone)]
        af.agent.state, af.agent.last_seen = state, time.time()  # AgentLink judges on wall time

    def close(self) -> None:
        self.hub.close()
        self.db.close()


@pytest.fixture
def stand(tmp_path: Path) -> Iterator[Stand]:
    s = Stand(tmp_path / "q.sqlite", load_mission(EXAMPLE))
    yield s
    s.close()


def _run(stand: Stand, until: float, step: float = 0.25) -> None:
    """Tick the queue every ``step`` simulated seconds; a started drone's agent takes off at
    once and is on its launch legs for its access time (then flies its cycle)."""
    access = {x.drone: x.access_s for x in stand.planbook.mission.schedule.slots}
    started: dict[int, float] = {}
    while stand.clock() < until:
        stand.queue.tick()
        for t, d in stand.pool.launches():
            if d not in started:
                started[d] = t
                stand.heard(d, AgentState.TAKING_OFF)
        for d, t in started.items():
            if stand.clock() - t >= access[d]:
                stand.heard(d, AgentState.FLYING)
        stand.now[0] += step


def test_launch_all_starts_each_drone_at_its_instant_with_time_division(stand: Stand) -> None:
    stand.on_pads()
    scheduled = stand.operator.launch()
    slots = stand.planbook.mission.schedule.slots
    assert sorted(s.drone for s in scheduled) == sorted(x.drone for x in slots)
    end = T0 + max(x.launch_s + x.access_s for x in slots) + 30.0
    _run(stand, end)
    started = dict((d, t) for t, d in stand.pool.launches())
    assert sorted(started) == sorted(x.drone for x in slots)  # each once
    for x in slots:  # never before its instant
        assert started[x.drone] >= T0 + x.launch_s - 1e-9, x
    access = {x.drone: x.access_s for x in slots}
    for a, b in stand.planbook.mission.clearance.access_conflicts():
        first, second = sorted((a, b), key=lambda d: started[d])
        assert started[second] - started[first] >= access[first], (a, b, started)


def test_drones_whose_access_legs_conflict_launch_one_after_the_other(tmp_path: Path) -> None:
    """Pads 2 m apart at the site: their launch/landing legs conflict. Launched at once, they
    still go one at a time, each after the other has finished its access legs."""
    mission = load_mission(
        EXAMPLE, {"pads.layout": "site", "pads.spacing_m": 2.0, "pads.altitude_m": 0.0}
    )
    stand = Stand(tmp_path / "q.sqlite", mission)
    try:
        conflicts = stand.planbook.mission.clearance.access_conflicts()
        assert conflicts, "the close pads must conflict for this test to mean anything"
        stand.on_pads()
        for d in stand.bindings.drones():  # every drone due at once (the queue's own check:
            stand.queue.schedule(d, T0, "test")  # this plan fails, so launch() refuses it)
        access = {x.drone: x.access_s for x in stand.planbook.mission.schedule.slots}
        _run(stand, T0 + sum(access.values()) + 10.0 * len(access))
        started = dict((d, t) for t, d in stand.pool.launches())
        assert sorted(started) == stand.bindings.drones()
        for a, b in conflicts:
            first, second = sorted((a, b), key=lambda d: started[d])
            assert started[second] - started[first] >= access[first], (a, b, started)
    finally:
        stand.close()


def _stand_at(stand: Stand, drone: int, enu: tuple[float, float]) -> None:
    """Drone ``drone``'s airframe stands at ENU ``enu`` (on the ground, 3-D fix)."""
    frame = stand.planbook.mission.plan.frame
    lat, lon, _ = (float(x) for x in frame.to_geodetic([enu[0], enu[1], 0.0]))
    af = stand.fleet.airframes[stand.bindings.sysid_of(drone)]
    af.lat, af.lon = lat, lon


def test_launches_off_their_pads_whose_paths_cross_fly_one_after_the_other(
    stand: Stand,
) -> None:
    """Two spares standing 3 m apart off their pads (the site): each path up to L and over to
    its i^1 was measured against the plan's legs only, not against the other. Due together,
    the second waits (said once) until the first has flown its path; a third, standing far
    from both, is not held up by them."""
    stand.on_pads()
    plan = stand.planbook.mission.plan
    base = plan.pads[0][:2] + np.array([0.0, -60.0])
    _stand_at(stand, 0, (float(base[0]), float(base[1])))
    _stand_at(stand, 1, (float(base[0]) + 3.0, float(base[1])))
    paths = {d: stand.site.path(d, stand.bindings.sysid_of(d)) for d in (0, 1)}
    assert all(p is not None and not p.from_pad for p in paths.values())
    for d in (0, 1, 2):
        stand.queue.schedule(d, T0, "test")
    access = {x.drone: x.access_s for x in stand.planbook.mission.schedule.slots}
    _run(stand, T0 + 3 * max(access.values()) + 60.0)
    started = dict((d, t) for t, d in stand.pool.launches())
    assert sorted(started) == [0, 1, 2]
    first, second = sorted((0, 1), key=lambda d: started[d])
    p = paths[first]
    assert p is not None
    assert started[second] - started[first] >= access[first] + p.seconds, started
    assert started[2] == pytest.approx(T0, abs=1e-3), "a launch from its pad waits for no own path"
    waits = [e for e in stand.db.events(limit=50) if e.kind == "launch_waits"]
    assert len(waits) == 1 and f"waits for drone {first}" in waits[0].message


def test_an_own_launch_path_stays_busy_until_a_drone_taken_off_it_is_down(
    stand: Stand,
) -> None:
    """Drone 0 launched off its pad and was taken off its launch in the climb (a pilot, a
    failsafe): it is in the air somewhere on its path, for as long as it takes. A crossing
    launch waits until it is on the ground, however long past the path's time."""
    stand.on_pads()
    base = stand.planbook.mission.plan.pads[0][:2] + np.array([0.0, -60.0])
    x, y = float(base[0]), float(base[1])
    _stand_at(stand, 0, (x, y))
    _stand_at(stand, 1, (x + 3.0, y))
    stand.queue.schedule(0, T0, "test")
    stand.queue.tick()
    assert [d for _, d in stand.pool.launches()] == [0]
    stand.heard(0, AgentState.TAKING_OFF)
    stand.queue.tick()  # its agent has taken the launch on
    stand.queue.schedule(1, T0, "test")
    stand.heard(0, AgentState.OVERRIDE)
    for _ in range(400):  # 100 s: far past the path's time
        stand.now[0] += 0.25
        stand.queue.tick()
    assert [d for _, d in stand.pool.launches()] == [0]
    stand.heard(0, AgentState.LANDED)
    stand.now[0] += 1.0
    stand.queue.tick()
    assert [d for _, d in stand.pool.launches()] == [0, 1]


def test_a_restarted_ocu_keeps_an_own_launch_path_under_way_busy(stand: Stand) -> None:
    """The OCU restarted while drone 0 was flying its launch from off its pad (kept in the
    database). Until its agent is heard, a crossing launch off the pad waits; once it is heard
    on its cycle past its path's time, the crossing launch goes."""
    stand.on_pads()
    base = stand.planbook.mission.plan.pads[0][:2] + np.array([0.0, -60.0])
    x, y = float(base[0]), float(base[1])
    stand.db.set_meta("launch_origins", f'{{"{stand.bindings.sysid_of(0)}": [0, {x}, {y}]}}')
    stand.db.close()
    again = Stand(stand.db_path, stand.mission, now=stand.now)
    try:
        again.on_pads()
        _stand_at(again, 1, (x + 3.0, y))
        again.fleet.airframes[again.bindings.sysid_of(0)].agent.state = None
        again.queue.schedule(1, T0, "test")
        again.queue.tick()
        assert again.pool.launches() == []  # drone 0 unheard: it may be on its path
        again.heard(0, AgentState.FLYING)
        heard = again.clock()
        path = launch_path(again.planbook.mission.plan, 0, np.array([x, y, 0.0]))
        assert not path.from_pad
        for _ in range(4 * int(path.seconds + 60)):  # bounded: a regression fails, not hangs
            if again.pool.launches():
                break
            again.now[0] += 0.25
            again.queue.tick()
        ((started, _),) = again.pool.launches()
        assert started - heard >= path.seconds  # heard at L: then its path's time
    finally:
        again.close()
    stand.db = Database(stand.db_path)  # for the fixture's close


def test_a_launch_aborted_before_it_was_heard_in_flight_can_be_launched_again(
    stand: Stand,
) -> None:
    """Drone 0's launch was accepted, and its agent aborted it (arming refused) before the OCU
    ever heard it in flight. It is not "launching" for ever: a while later it can be
    scheduled again (it used to be refused as queued, and was never relaunched)."""
    stand.on_pads()
    stand.queue.schedule(0, T0, "test")
    stand.queue.tick()
    assert [d for _, d in stand.pool.launches()] == [0]
    stand.queue.sent(0, stand.clock())  # (the pool's _launch: MISSION_START accepted)
    stand.heard(0, AgentState.ABORTED)
    stand.now[0] += 5.0
    stand.queue.tick()
    assert stand.queue.queued(0)  # just sent: its agent may not be heard yet
    stand.now[0] += TAKEN_S
    stand.queue.tick()
    assert not stand.queue.queued(0)
    assert stand.queue.schedule(0, stand.clock(), "again") is not None


def test_a_due_launch_waits_for_its_agent_then_is_tried(stand: Stand) -> None:
    stand.on_pads(agents=False)
    stand.operator.launch([0])
    stand.queue.tick()
    assert stand.pool.launches() == [] and 0 in stand.queue.pending
    waits = [e for e in stand.db.events(limit=20) if e.kind == "launch_waits"]
    assert len(waits) == 1 and "for its agent" in waits[0].message
    for _ in range(int(AGENT_WAIT_S / 0.5) - 2):  # said once, not per tick
        stand.now[0] += 0.5
        stand.queue.tick()
    assert stand.pool.launches() == []
    assert len([e for e in stand.db.events(limit=50) if e.kind == "launch_waits"]) == 1
    stand.now[0] += 2.0
    stand.queue.tick()
    assert [d for _, d in stand.pool.launches()] == [0]  # tried: it fails saying why


def test_stop_all_holds_the_queue_and_a_restart_resumes_shifted(stand: Stand) -> None:
    stand.on_pads()
    stand.operator.launch()
    dues = {d: s.due for d, s in stand.queue.pending.items()}
    stand.db.close()
    stand.now[0] += 100.0 + min(dues.values()) - T0  # down past the first launch instant
    again = Stand(stand.db_path, stand.mission, now=stand.now)
    try:
        resumed = {d: s.due for d, s in again.queue.pending.items()}
        assert resumed.keys() == dues.keys()
        shifts = [resumed[d] - dues[d] for d in dues]  # the spacing is kept (dues stored in ms)
        assert max(shifts) - min(shifts) < 0.005
        assert min(resumed.values()) == pytest.approx(stand.clock(), abs=0.005)
        # ... and the first launch, overdue by the downtime, is due now
        again.operator.stop()
        assert again.queue.pending == {} and again.queue.stopping
        again.queue.tick()
        assert again.pool.launches() == []
    finally:
        again.close()
    stand.db = Database(stand.db_path)  # for the fixture's close


@pytest.mark.parametrize("late_rounds", [0.1, 0.4])
def test_a_swap_due_while_the_ocu_was_down_keeps_its_phase(
    stand: Stand, late_rounds: float
) -> None:
    """A swap's launch was due while the OCU was down. Shifted by the downtime like the
    launch-all's (whose spacing is what counts), it left 340 s off its phase and the soak's
    drone 0 was away 1.57 rounds. A drone with a phase flown keeps it: once the vehicles are
    heard again, its launch is timed on its next phase from the pass kept — unless the phase
    was missed by at most LATE_SHARE of a round: then it leaves at once (soak Q's swap
    a round late left its ID away 1.56 rounds; late by a tenth, 1.1)."""
    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0 - 5000.0))
    sysid = stand.bindings.sysid_of(0)
    access = next(s.access_s for s in stand.planbook.mission.schedule.slots if s.drone == 0)

    def hear(clock: Any, until: float) -> None:  # the vehicle's clock: x1, booted at T0 - 100
        while stand.now[0] < until:
            clock.heard(sysid, 100.0 + stand.now[0] - T0, stand.now[0])
            stand.now[0] += 0.5

    hear(stand.fleet.mission_clock, T0 + 20.0)
    af = stand.fleet.airframes[sysid]
    home = waypoint_table(stand.planbook.mission.plan).low_seq(0)
    phases = stand.queue.phases
    phases.on_reached(WaypointReached(af, home, T0 + 20.0))
    passed = phases._m(phases.last(0))  # type: ignore[arg-type]
    round_m = phases.round_m(0)
    due = phases.next_launch(0, stand.clock())
    stand.queue.schedule(0, due, "swap")
    phases._saved_at = -math.inf
    phases._save(stand.clock())
    stand.db.close()
    stand.now[0] = due + late_rounds * round_m - 2.0  # down past its launch instant
    again = Stand(stand.db_path, stand.mission, now=stand.now)
    try:
        again.on_pads()
        assert again.queue.pending[0].due == math.inf  # not before the vehicles are heard
        hear(again.fleet.mission_clock, stand.now[0] + 2.0)
        again.queue.tick()
        resumed = again.queue.pending.get(0)
        assert 0.1 < LATE_SHARE < 0.4  # (the two cases fall either side of it)
        if late_rounds == 0.1:  # just missed: launched now, not a round later
            assert 0 in again.queue.launching or (
                resumed is not None and resumed.due <= stand.clock() + 1.0
            )
        else:
            assert resumed is not None and resumed.due > stand.clock()
            at_i1 = again.fleet.mission_clock.at(resumed.due) + access
            rounds = (at_i1 - passed) / round_m
            assert abs(rounds - round(rounds)) < 1e-3, "off its phase"
            assert resumed.due - stand.clock() < round_m  # its next phase, not later
    finally:
        again.close()
    stand.db = Database(stand.db_path)  # for the fixture's close


def test_a_swap_missed_while_the_ocu_was_down_is_judged_late_on_the_vehicles_clock(
    stand: Stand,
) -> None:
    """A swap due while the OCU was down, missed by a tenth of a round, leaves at once. Its
    lateness was judged on its wall due, reckoned at the vehicles' rate when it was scheduled:
    a stand-in that ran faster since (x1.5 for x1) had passed the due on its clock while the
    wall due was still ahead, and the swap was timed a round later (the soak's drone 2: its ID
    away two rounds, the airframe held back from the pool, and the next ID's swap a round late
    for want of one). The due's mission time is kept with it and judged on the mission clock."""
    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0 - 5000.0))
    sysid = stand.bindings.sysid_of(0)
    boot = [100.0]

    def hear(clock: Any, until: float, rate: float) -> None:  # the vehicle's clock
        while stand.now[0] < until:
            clock.heard(sysid, boot[0], stand.now[0])
            stand.now[0] += 0.5
            boot[0] += 0.5 * rate

    hear(stand.fleet.mission_clock, T0 + 20.0, 1.0)
    af = stand.fleet.airframes[sysid]
    phases = stand.queue.phases
    phases.on_reached(WaypointReached(af, waypoint_table(stand.planbook.mission.plan).low_seq(0),
                                      T0 + 20.0))  # fmt: skip
    round_m = phases.round_m(0)
    due = phases.next_launch(0, stand.clock())
    sch = stand.queue.schedule(0, due, "swap")
    assert sch is not None and sch.mission is not None
    phases._saved_at = -math.inf
    phases._save(stand.clock())
    stand.db.close()
    # down; the stand-in runs at x1.5 from here: its clock passes the due by a tenth of a round
    # while the wall due is still ahead
    since, m0 = stand.now[0], phases.clock.at(stand.now[0])
    stand.now[0] = since + (sch.mission - m0 + 0.1 * round_m) / 1.5
    boot[0] += 1.5 * (stand.now[0] - since)
    assert stand.now[0] < due
    again = Stand(stand.db_path, stand.mission, now=stand.now)
    try:
        again.on_pads()
        hear(again.fleet.mission_clock, stand.now[0] + 1.0, 1.5)
        assert again.fleet.mission_clock.continuous
        again.queue.tick()
        resumed = again.queue.pending.get(0)
        assert 0 in again.queue.launching or (
            resumed is not None and resumed.due <= stand.clock() + 1.0
        ), "timed a round later"
    finally:
        again.close()
    stand.db = Database(stand.db_path)  # for the fixture's close


@settings(max_examples=200, deadline=None)
@given(since=st.floats(0.0, 1e6), scale=st.sampled_from([1.0, 10.0, 50.0]), pick=st.integers(0))
def test_relaunch_instant_keeps_the_phase(
    tmp_path_factory: pytest.TempPathFactory, since: float, scale: float, pick: int
) -> None:
    """A recharged drone relaunches at the first instant after now that puts it back at its
    scheduled phase: epoch + (launch_s + m * period) / scale, m >= 1 (so within one round,
    unless that is the first one)."""
    stand = _phase_stand(tmp_path_factory)
    stand.queue.time_scale = scale
    assert stand.queue.access.clock.rate == stand.queue.phases.time_scale == scale
    slots = stand.planbook.mission.schedule.slots
    slot = slots[pick % len(slots)]
    period = float(stand.planbook.mission.schedule.round_s[slot.drone])
    stand.db.set_meta("epoch", str(T0))
    now = T0 + since / scale
    due = _policy(stand).next_phase(slot.drone, now)
    assert due > now - 1e-6
    m = ((due - T0) * scale - slot.launch_s) / period
    assert m == pytest.approx(round(m), abs=1e-6) and round(m) >= 1
    assert due - now <= period / scale + 1e-6 or round(m) == 1


_STANDS: dict[str, Stand] = {}


def _phase_stand(factory: pytest.TempPathFactory) -> Stand:
    if "s" not in _STANDS:  # one stand for every example: the policy's arithmetic only
        _STANDS["s"] = Stand(factory.mktemp("phase") / "q.sqlite", load_mission(EXAMPLE))
    return _STANDS["s"]


def _policy(stand: Stand, **extra: Any) -> RechargePolicy:
    """The stand's recharge policy (``extra``: its agent link, its fleet)."""
    return RechargePolicy(
        queue=stand.queue, bindings=stand.bindings, planbook=stand.planbook, db=stand.db,
        events=stand.events, site=stand.site, recharger=Recharger(), pool=stand.pool,
        persistent=True, **extra,
    )  # fmt: skip


def _phases(stand: Stand, scale: float, clock: MissionClock | None = None) -> Phases:
    """Phases on the stand's database, as a (re)started OCU makes them."""
    return Phases(
        planbook=stand.planbook, bindings=stand.bindings, db=stand.db, time_scale=scale,
        clock=clock,
    )  # fmt: skip


def test_a_landed_charged_drone_relaunches_at_its_phase(stand: Stand) -> None:
    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    stand.now[0] = T0 + 1000.0
    policy = _policy(stand)
    for d in stand.bindings.drones():
        stand.heard(d, AgentState.LANDED)
        stand.fleet.airframes[stand.bindings.sysid_of(d)].battery_pct = 100
    policy.tick()  # first: the maintenance site is asked to recharge every drone
    recharges = [a for _, name, a in stand.pool.calls if name == "_recharge"]
    assert sorted(a[0] for a in recharges) == stand.bindings.drones()
    assert stand.queue.pending == {}
    policy.tick()  # then, charged: each relaunches at its own phase
    due = {d: s.due for d, s in stand.queue.pending.items()}
    assert sorted(due) == stand.bindings.drones()
    for d, t in due.items():
        assert t == pytest.approx(policy.next_phase(d, stand.clock()), abs=1e-3)
    stand.queue.hold([0])  # a drone the operator holds is not relaunched
    stand.queue.cancel("test")
    policy.tick()
    assert 0 not in stand.queue.pending


def _on_cycle(
    stand: Stand, drone: int, left: float, round_cost: float, need: float, rounds: int
) -> None:
    """The drone on its cycle, its last i^1 pass 10 s ago, its agent reporting these figures."""
    stand.heard(drone, AgentState.FLYING)
    a = stand.fleet.airframes[stand.bindings.sysid_of(drone)].agent
    a.energy_left, a.energy_round, a.energy_need, a.rounds = left, round_cost, need, rounds
    stand.queue.phases.passes[drone] = Pass(stand.clock() - 10.0)


def test_a_coverage_forecast_alarm_waits_for_a_measured_round(stand: Stand) -> None:
    """Every drone on its cycle, each holding too little for another round: all four leave
    at their next pass, with no spare, so neighbours are away together. While their agents'
    round costs are priors (no round flown yet: the forecast is pessimistic and settles once
    measured) this is served as a forecast only; once measured, it is an alarm."""
    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    stand.now[0] = T0 + 100.0
    policy = _policy(stand)
    for d in stand.bindings.drones():
        _on_cycle(stand, d, 0.30, 0.2, 0.35, rounds=0)

    def alarms() -> list[str]:
        return [e.message for e in stand.db.events(limit=50) if e.kind == "coverage_forecast"]

    policy.stagger(stand.clock())
    assert policy.forecast and alarms() == []  # forecast, not yet alarmed
    for d in stand.bindings.drones():
        stand.fleet.airframes[stand.bindings.sysid_of(d)].agent.rounds = 1
    policy.stagger(stand.clock())
    (said,) = alarms()
    assert "away together" in said


def test_no_coverage_alarm_while_a_charged_airframe_takes_over_every_departure(
    tmp_path: Path,
) -> None:
    """soak20, every drone on its cycle at its phase with battery for several rounds, and
    charged spares at the site: every ID is forecast back a round after it leaves (the
    operator sees when), also one whose drone flies home before the OCU has timed its
    swap, and nothing is alarmed. The forecast left those returns open, and the alarm fired
    for every pair of the 8-hour soak once per quiet period while no vertex waited over
    1.01 rounds."""
    import time

    stand = _soak20_at_epoch(tmp_path)
    try:
        mission = stand.planbook.mission
        t = float(mission.schedule.round_s.max())
        stand.now[0] = now = T0 + max(s.cycle_start_s for s in mission.schedule.slots) + 3.2 * t
        policy = RechargePolicy(
            queue=stand.queue, bindings=stand.bindings, planbook=stand.planbook, db=stand.db,
            events=stand.events, site=stand.site, recharger=Recharger(), pool=stand.pool,
            persistent=True, fleet=stand.fleet,
        )  # fmt: skip
        for s in mission.schedule.slots:  # each at its last pass on the schedule, with
            # battery to reach any pass of its slot (a full one flies the pattern's 4 rounds)
            _on_cycle(stand, s.drone, 0.95, 0.15, 0.3, rounds=2)
            stand.fleet.airframes[stand.bindings.sysid_of(s.drone)].agent.energy_back = 0.5
            m = math.floor((now - T0 - s.cycle_start_s) / t)
            stand.queue.phases.passes[s.drone] = Pass(T0 + s.cycle_start_s + m * t, index=m)
        pad = mission.plan.pads_geodetic()[0]
        for sysid in range(90, 97):  # the advisor's spares, charged, at the site
            spare = Airframe(sysid=sysid, first_seen=now)
            spare.lat, spare.lon, spare.gps_fix = float(pad[0]) - 0.001, float(pad[1]), 3
            spare.alt_rel_m, spare.battery_pct, spare.last_seen = 0.0, 100, now
            spare.agent.state, spare.agent.last_seen = AgentState.IDLE, time.time()
            stand.fleet.airframes[sysid] = spare

        def alarms() -> list[str]:
            return [e.message for e in stand.db.events(limit=50) if e.kind == "coverage_forecast"]

        policy.stagger(now)
        served = {f["drone"]: f for f in policy.json(now)["drones"]}
        assert sorted(served) == stand.bindings.drones()
        for f in served.values():
            assert f["departs_in_s"] is not None and f["back_in_s"] is not None, f
            assert f["back_in_s"] == pytest.approx(f["departs_in_s"] + t, abs=1.0)
        assert alarms() == []
        # a drone its battery turned home at its last pass flies home: a spare will take its
        # ID over once it has landed (the OCU times that launch then)
        d = min(policy.told, key=lambda x: served[x]["departs_in_s"])
        stand.heard(d, AgentState.RETURNING)
        policy.stagger(now)
        away = {f["drone"]: f for f in policy.json(now)["drones"]}[d]
        assert away["next_pass_in_s"] is None and away["back_in_s"] is not None
        assert alarms() == []
        # landed, and the swap's launch has left the queue but is not in the air yet: the ID
        # is back when that launch reaches i^1
        stand.heard(d, AgentState.LANDED)
        stand.queue.launching.add(d)
        duty = policy.duties(now)[d]
        assert duty.back_s == pytest.approx(now + policy._access_wall(d), abs=1e-3)
        policy.stagger(now)
        assert alarms() == []
        # sent, its agent not yet heard taking off: back at the launch's own arrival
        stand.queue.phases.launched(d, stand.bindings.sysid_of(d), now, 400.0)
        stand.heard(d, AgentState.IDLE)
        arrival = stand.queue.phases.arrival(d, now + 1.0)
        assert arrival is not None and arrival > now + 1.0 + policy._access_wall(d) + 100.0
        assert policy.duties(now + 1.0)[d].back_s == pytest.approx(arrival, abs=1e-3)
    finally:
        stand.close()


def test_a_first_pass_forecast_uses_the_airframes_measured_round_not_its_prior(
    stand: Stand,
) -> None:
    """An airframe flown again (a spare swapped in) has only its agent's prior at its first
    pass, which prices a round dearer: its departure is forecast from the round its agent
    measured on its last flight (also after a restart of the OCU), not from the prior."""
    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    stand.now[0] = T0 + 100.0
    policy = _policy(stand)
    _on_cycle(stand, 0, 0.60, 0.15, 0.40, rounds=2)  # measured
    measured = policy.duties(stand.clock())[0]
    _on_cycle(stand, 0, 0.93, 0.23, 0.48, rounds=0)  # flown again: its prior
    prior_only = departure_s(
        now_s=stand.clock(), next_pass_s=measured.next_pass_s or 0.0, round_s=measured.round_s,
        left=0.93, round_cost=0.23, need=0.48,
    )  # fmt: skip
    want = departure_s(
        now_s=stand.clock(), next_pass_s=measured.next_pass_s or 0.0, round_s=measured.round_s,
        left=0.93, round_cost=0.15, need=0.40,
    )  # fmt: skip
    assert want >= prior_only + measured.round_s - 1e-6  # the prior would cost a round or more
    assert policy.duties(stand.clock())[0].depart_s == pytest.approx(want, abs=1e-3)
    again = _policy(stand)  # a restarted OCU still knows the airframe's measured round
    assert again.duties(stand.clock())[0].depart_s == pytest.approx(want, abs=1e-3)
    _on_cycle(stand, 1, 0.93, 0.30, 0.60, rounds=0)  # never flown: its prior (dearer)
    profile = sortie(
        shapes(stand.planbook.mission.plan, 0, stand.planbook.mission.schedule),
        battery_wh=stand.mission.airframe.battery_wh, power_w=stand.mission.airframe.power_w,
        climb_power_w=stand.mission.airframe.climb_power_w,
        climb_speed_mps=stand.mission.climb_speed_mps,
    )  # fmt: skip
    by_profile = departure_s(
        now_s=stand.clock(), next_pass_s=measured.next_pass_s or 0.0, round_s=measured.round_s,
        left=0.93, round_cost=profile.round_cost, need=profile.need,
    )  # fmt: skip
    by_its_prior = departure_s(
        now_s=stand.clock(), next_pass_s=measured.next_pass_s or 0.0, round_s=measured.round_s,
        left=0.93, round_cost=0.30, need=0.60,
    )  # fmt: skip
    assert abs(by_profile - by_its_prior) > 1.0  # (the two differ: the test can tell them apart)
    # never flown: the airframe profile's round (as the advisor flies it), not the prior
    assert again.duties(stand.clock())[1].depart_s == pytest.approx(by_profile, abs=1e-3)
    # ... unless even its prior outlasts the profile: a bigger battery than the profile's (its
    # fractions are of the profile's battery), forecast from its own prior
    big = (profile.round_cost / 5.0 * 2.0, profile.need / 5.0 * 2.0)  # 5x the battery, prior 2x
    _on_cycle(stand, 2, 0.99, big[0], big[1], rounds=0)
    by_prior = departure_s(
        now_s=stand.clock(), next_pass_s=measured.next_pass_s or 0.0, round_s=measured.round_s,
        left=0.99, round_cost=big[0], need=big[1],
    )  # fmt: skip
    by_profile_big = departure_s(
        now_s=stand.clock(), next_pass_s=measured.next_pass_s or 0.0, round_s=measured.round_s,
        left=0.99, round_cost=profile.round_cost, need=profile.need,
    )  # fmt: skip
    assert by_prior > by_profile_big + measured.round_s  # (the two differ by rounds)
    assert again.duties(stand.clock())[2].depart_s == pytest.approx(by_prior, abs=1e-3)


def test_a_launch_before_the_vehicles_rate_is_measured_is_due_on_their_clock(
    stand: Stand,
) -> None:
    """The soak's launch-all came a second after the OCU started, before it had measured the
    vehicles' rate (that takes ~16 s): the first drones' launches were timed on the configured
    x10 for the x3.9 flown and left up to 84 s off their phases. The mission time now is the
    vehicles' readings even then; a launch due 100 mission s ahead leaves when their clock
    gets there (25 wall s at x4), not when the configured rate said (10 wall s)."""
    stand.on_pads()
    clock = stand.fleet.mission_clock
    clock.scale = 10.0  # asked for x10; the vehicles fly x4
    sysid = stand.bindings.sysid_of(0)

    def hear() -> None:
        clock.heard(sysid, 100.0 + 4.0 * (stand.clock() - T0), stand.clock())

    hear()
    start = clock.at(stand.clock())
    due = stand.clock() + clock.wall_s(100.0)
    assert due == pytest.approx(T0 + 10.0)  # (the configured rate's guess)
    stand.queue.schedule(0, due, "test")
    while not stand.pool.launches() and stand.clock() < T0 + 60.0:
        stand.now[0] += 0.25
        hear()
        stand.queue.tick()
    assert stand.pool.launches(), "never launched"
    at = stand.pool.launches()[0][0]
    assert clock.at(at) - start == pytest.approx(100.0, abs=1.5)
    assert at - T0 == pytest.approx(25.0, abs=0.5)


def test_scheduled_is_persisted_with_its_due(stand: Stand) -> None:
    stand.on_pads()
    s = stand.queue.schedule(1, T0 + 5.0, "test")
    assert isinstance(s, Scheduled) and stand.queue.schedule(1, T0 + 6.0, "again") is None
    (row,) = [c for c in stand.db.commands(kind="launch_scheduled") if c.status == "pending"]
    wall, mission = _due(row.detail)
    assert row.drone == 1 and wall == pytest.approx(T0 + 5.0, abs=1e-3)
    assert mission == pytest.approx(stand.queue.phases.clock.at(T0 + 5.0), abs=1e-3)


def test_a_new_plan_forgets_every_launch_hold_stop_and_the_epoch(stand: Stand) -> None:
    stand.on_pads()
    stand.operator.launch()
    stand.queue.launching.add(3)  # a launch whose agent never said it was up
    stand.queue.hold([1])
    stand.queue.set_stopping(True)
    stand.queue.on_plan(PlanChanged(stand.planbook.mission, "new"))
    assert stand.queue.pending == {} and stand.queue.launching == set()
    assert stand.queue.held == set() and not stand.queue.stopping
    assert stand.db.get_meta("epoch") == ""
    assert all(c.status != "pending" for c in stand.db.commands(kind="launch_scheduled"))
    stand.queue.schedule(0, T0 + 10.0, "test")
    stand.queue.on_plan(PlanChanged(stand.planbook.mission, "edit"))  # an edit keeps them
    assert list(stand.queue.pending) == [0]


def test_a_swap_is_timed_on_the_vehicles_clock_when_the_stand_in_runs_slow(
    stand: Stand,
) -> None:
    """A stand-in set to x20 that a busy machine slows to x14: every i^1 pass of drone 0 comes
    1.1 model rounds of the vehicles' own clock apart (braking at vertices), 1.57 model rounds
    of wall time at x20. The spare's launch is timed on the vehicles' clock (their
    GLOBAL_POSITION_INT time_boot_ms): it reaches i^1 a round after the ID last passed there,
    never earlier — on the wall clock it came half a round early. Then the stand-in speeds up
    to x20 before the launch is due, and the queue moves the launch with it."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.queue.time_scale = 20.0
    stand.db.set_meta("epoch", str(T0))
    plan = stand.planbook.mission.plan
    nominal = float(stand.planbook.mission.schedule.round_s[0])
    round_m = 1.1 * nominal
    home = waypoint_table(plan).low_seq(0)
    sysids = [stand.bindings.sysid_of(d) for d in stand.bindings.drones()]
    mavs = {s: mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in sysids}
    mission = [0.0]

    def fly(wall_s: float, rate: float) -> None:
        steps = math.ceil(wall_s / 0.25 - 1e-9)
        for _ in range(steps):
            dt = wall_s / steps
            stand.now[0] += dt
            mission[0] += dt * rate
            for s, mav in mavs.items():
                msg = mavlink.MAVLink_global_position_int_message(
                    int((mission[0] + 50.0 * s) * 1000), 0, 0, 0, 0, 0, 0, 0, 0
                )
                stand.fleet.handle(mav.decode(bytearray(msg.pack(mav))))

    af = stand.fleet.airframes[stand.bindings.sysid_of(0)]
    fly(10.0, 14.0)
    passes = []
    for i in range(3):  # three passes of drone 0, a flown round apart on its own clock
        stand.queue.phases.on_reached(WaypointReached(af, home, stand.clock()))
        passes.append(mission[0])
        fly(round_m / 14.0 * (1.0 if i < 2 else 0.5), 14.0)  # (swapped half a round after)
    assert stand.queue.phases.round_m(0) == pytest.approx(round_m, rel=1e-3)  # taken, not 1.57x
    access = 40.0  #: the spare's flight to i^1 (mission s)
    now = stand.clock()
    due = stand.queue.phases.next_launch(0, now, access_s=access)
    arrives = mission[0] + (due - now) * 14.0 + access  # launched at due, the stand-in at x14
    assert arrives == pytest.approx(passes[-1] + round_m, abs=0.5)  # (its next phase)
    assert arrives >= passes[-1] + round_m - 0.01  # never earlier than a round after its last
    # scheduled, then the stand-in speeds up to x20: the launch is due sooner on the wall clock
    stand.queue.schedule(0, due, "swap")
    left = due - now
    fly(0.5 * left, 20.0)
    stand.queue.tick()
    moved = stand.queue.due(0)
    assert moved is not None and moved < due - 0.1 * left
    # at x20 from here, it still reaches i^1 at the phase, within what the rate's lag costs:
    # the clock reads the vehicles' least-late reading of a window (up to WINDOW_S old) on a
    # rate still partly x14, so it misjudges by at most 6 mission s per wall s of that window
    # and of the time left
    ahead = moved - stand.clock()
    arrives = mission[0] + ahead * 20.0 + access
    lag = (WINDOW_S + ahead) * (20.0 - 14.0)
    assert abs(arrives - (passes[-1] + round_m)) <= lag < 0.25 * round_m


def test_a_sortie_cut_short_is_forecast_back_within_its_charge_not_a_full_one(
    tmp_path: Path,
) -> None:
    """With no spare, an ID whose drone leaves its cycle is back when its own airframe has
    charged what it used. A sortie cut short to keep the pattern lands with most of its
    battery: forecast as a full charge (the old rule), its window ran three rounds and more,
    neighbours were told home early to keep clear of it, and the pattern's phase-in ran dry."""
    base = load_mission(EXAMPLE)
    mission = base.model_copy(
        update={"airframe": base.airframe.model_copy(update={"charge_s": 1800.0})}
    )
    stand = Stand(tmp_path / "q.sqlite", mission)
    try:
        stand.on_pads()
        stand.db.set_meta("epoch", str(T0))
        stand.now[0] = T0 + 100.0
        policy = _policy(stand)
        _on_cycle(stand, 0, 0.90, 0.05, 0.40, rounds=1)  # cut short: most of its battery left
        _on_cycle(stand, 1, 0.42, 0.05, 0.40, rounds=1)  # at its last pass: the reserve left
        for d in (0, 1):
            stand.fleet.airframes[stand.bindings.sysid_of(d)].agent.energy_back = 0.06
        duties = policy.duties(stand.clock())
        policy._free = []  # no spare: only its own airframe can fly the ID again
        cut, spent = duties[0], duties[1]
        assert cut.next_pass_s is not None and spent.next_pass_s is not None
        share = (cut.next_pass_s - stand.clock()) / cut.round_s
        landed_with = 0.90 - 0.05 * share - 0.03  # its next pass, then the way back (0.06/2)
        assert policy._to_charge(cut, cut.next_pass_s) == pytest.approx(0.95 - landed_with)
        access = policy._access_wall(0)
        rounds = math.ceil((2 * access + (0.95 - landed_with) * 1800.0) / cut.round_s)
        away = policy._away(cut, cut.next_pass_s)
        assert away == pytest.approx(max(1, rounds) * cut.round_s)
        assert policy._away(spent, spent.next_pass_s) > away + cut.round_s  # a full charge
        old = math.ceil((2 * access + 0.8 * 1800.0) / cut.round_s) * cut.round_s
        assert away < old - cut.round_s  # (the old rule's figure: the test tells them apart)
    finally:
        stand.close()


def test_the_patterns_sortie_length_holds_through_a_dip(stand: Stand) -> None:
    """Every cell's pattern follows the shortest sortie the airframes fly; each change of it
    moves every drone's slot. A figure that dips for a moment (a gusty round, a landed
    airframe's last figures) changed it, and spares that had just taken over were told home
    after one round. A new figure is taken once it has stood for PERIOD_HOLD_ROUNDS rounds."""
    from ocu.service.recharge import PERIOD_HOLD_ROUNDS

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    stand.now[0] = T0 + 100.0
    policy = RechargePolicy(
        queue=stand.queue, bindings=stand.bindings, planbook=stand.planbook, db=stand.db,
        events=stand.events, site=stand.site, recharger=Recharger(), pool=stand.pool,
        persistent=True, fleet=stand.fleet,
    )  # fmt: skip
    for d in stand.bindings.drones():  # sorties of 3 rounds: (1 - 0.5) / 0.2 -> 2 more
        _on_cycle(stand, d, 0.9, 0.2, 0.5, rounds=1)
    assert policy._shortest_sortie(stand.clock()) == 3
    weak = stand.fleet.airframes[stand.bindings.sysid_of(2)].agent
    round_wall = policy._round_wall(0)
    weak.energy_round = 0.6  # a dip: it would fly 1 round
    for step in range(PERIOD_HOLD_ROUNDS * 2):
        stand.now[0] += round_wall / 2
        assert policy._shortest_sortie(stand.clock()) == 3, step  # not for a moment
        if step == 2:
            weak.energy_round = 0.2  # back: the dip is forgotten
        if step == 3:
            weak.energy_round = 0.6
    # ... and a figure that stands is taken
    for _ in range(PERIOD_HOLD_ROUNDS * 2 + 1):
        stand.now[0] += round_wall / 2
        got = policy._shortest_sortie(stand.clock())
    assert got == 1
    # a landed airframe's figures (its last flight's) do not count
    weak.energy_round, weak.state = 0.5, AgentState.LANDED
    assert policy._weakest() == 3


def test_the_patterns_sortie_length_is_kept_across_a_restart(stand: Stand) -> None:
    """The sortie length in force survives a restart of the OCU: the restarted one holds it
    until a new figure has stood PERIOD_HOLD_ROUNDS rounds, as the one before would have.
    Taken afresh from its first reading, every slot moved at once: after the 8-hour soak's
    first OCU kill drones 10, 17 and 18 were told home two and three rounds after their last
    departures instead of four, and their vertices waited 1.6 rounds. Another plan's figure is
    not taken."""
    from ocu.service.recharge import PERIOD_HOLD_ROUNDS

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    stand.now[0] = T0 + 100.0

    def policy() -> RechargePolicy:
        return RechargePolicy(
            queue=stand.queue, bindings=stand.bindings, planbook=stand.planbook, db=stand.db,
            events=stand.events, site=stand.site, recharger=Recharger(), pool=stand.pool,
            persistent=True, fleet=stand.fleet,
        )  # fmt: skip

    before = policy()
    for d in stand.bindings.drones():  # sorties of 3 rounds: (1 - 0.5) / 0.2 -> 2 more
        _on_cycle(stand, d, 0.9, 0.2, 0.5, rounds=1)
    assert before._shortest_sortie(stand.clock()) == 3
    weak = stand.fleet.airframes[stand.bindings.sysid_of(2)].agent
    weak.energy_round = 0.6  # what the restarted OCU reads first: it would fly 1 round
    after = policy()  # the OCU restarted
    round_wall = after._round_wall(0)
    assert after._shortest_sortie(stand.clock()) == 3
    stand.now[0] += 0.9 * PERIOD_HOLD_ROUNDS * round_wall
    assert after._shortest_sortie(stand.clock()) == 3  # held, as before the restart
    stand.now[0] += 0.2 * PERIOD_HOLD_ROUNDS * round_wall
    assert after._shortest_sortie(stand.clock()) == 1  # ... until the new figure stood
    said = [e.message for e in stand.db.events(limit=50) if e.kind == "rotation"]
    assert len(said) == 1 and "sorties of 1 round(s)" in said[0], said  # (the change, once)
    stand.db.set_meta(
        "rotation_period", stand.db.get_meta("rotation_period").replace('"plan": ', '"plan": 9')
    )  # (kept for another plan)
    assert policy()._shortest_sortie(stand.clock()) == 1


def test_a_restarted_ocu_counts_each_drones_passes_on_from_its_last(stand: Stand) -> None:
    """A pass's index (rounds since its first on the schedule) sets which passes the pattern
    lets a drone leave at. A restarted OCU counted it from the schedule's epoch, hours back, at
    the configured speedup: a stand-in at x14 for x20 put every index astray. It counts on from
    the drone's last pass before the restart (kept in the database), at the vehicles' rate."""
    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    hours = 3 * 3600.0 / 14.0  # three simulated hours at x14, in wall seconds
    stand.db.set_meta("epoch", str(T0 - hours))
    plan = stand.planbook.mission.plan
    nominal = float(stand.planbook.mission.schedule.round_s[0])
    af = stand.fleet.airframes[stand.bindings.sysid_of(0)]
    home = waypoint_table(plan).low_seq(0)

    def restarted(at: float) -> Phases:
        clock = MissionClock(20.0)
        for i in range(200):  # its vehicles heard for 50 s at x14 before
            clock.heard(1, 1000.0 + i * 0.25 * 14.0, at - 50.0 + i * 0.25)
        return _phases(stand, 20.0, clock)

    first = restarted(T0)
    first.on_reached(WaypointReached(af, home, T0))  # (from the epoch: some index)
    index = first.last(0).index  # type: ignore[union-attr]
    first.on_reached(WaypointReached(af, home, T0 + nominal / 14.0))
    assert first.last(0).index == index + 1  # type: ignore[union-attr]
    first._saved_at = -math.inf
    first._save(T0 + nominal / 14.0)
    again = restarted(T0 + 3 * nominal / 14.0)  # the OCU restarted; two rounds later a pass
    again.on_reached(WaypointReached(af, home, T0 + 3 * nominal / 14.0))
    assert again.last(0).index == index + 3  # type: ignore[union-attr]


def test_a_swap_for_an_id_away_across_a_restart_flies_its_sortie(tmp_path: Path) -> None:
    """An ID left its cycle at its slot's pass; the OCU restarted; the charged airframe that
    takes it over arrives at the pass after. The restarted OCU counted the pass index of an ID
    with no pass since the restart from the schedule's epoch, not from its last pass kept:
    with rounds flown a tenth longer than the model's (wind, the braking at every vertex) the
    epoch's count had the arrival on the slot, and the swap was told home as it arrived (the
    soak's drones 13 and 16: their IDs away two rounds, their vertices waited 1.58). Counted
    on from the pass kept, the swap flies its whole sortie, to its slot's next pass."""
    from ocu.planning.endurance import cell_pattern
    from ocu.service.phases import PASSES_META

    stand = _soak20_at_epoch(tmp_path)
    mission = stand.planbook.mission
    policy = _policy(stand)
    pat = cell_pattern(mission.plan, mission.schedule, 0, policy._shortest_sortie(T0))
    assert pat is not None and pat.period > 1
    slots = {x.drone: x for x in mission.schedule.slots}
    drone = next(d for d in pat.slot if d in slots)
    nominal = float(mission.schedule.round_s[drone])
    flown = 1.1 * nominal  # (measured between its passes)

    def at(index: int) -> float:  # its passes, a round flown a tenth long each
        return T0 + slots[drone].cycle_start_s + index * flown

    def by_epoch(t: float) -> int:
        return round((t - T0 - slots[drone].cycle_start_s) / nominal)

    # the departure (an index of its slot) after which the epoch's count puts the next pass
    # on the slot too: the case that sent the swap home
    left = next(
        (m for m in range(pat.slot[drone], 400, pat.period)
         if m > 0 and by_epoch(at(m + 1)) % pat.period == pat.slot[drone]),
        None,
    )  # fmt: skip
    assert left is not None
    stand.db.set_meta(PASSES_META, json.dumps({str(drone): [at(left), left, flown, at(left)]}))
    stand.db.close()
    arrive = at(left + 1)
    stand.now[0] = arrive - 30.0
    again = Stand(stand.db_path, stand.mission, now=stand.now)  # the OCU restarted
    try:
        again.on_pads()
        again.queue.time_scale = 1.0
        assert again.queue.phases.index_at(drone, arrive) == left + 1
        sysid = again.bindings.sysid_of(drone)
        access = slots[drone].access_s
        again.queue.phases.launched(drone, sysid, arrive - access, access)
        again.heard(drone, AgentState.TAKING_OFF)
        a = again.fleet.airframes[sysid].agent
        a.energy_left, a.energy_round, a.energy_need, a.rounds = 0.99, None, None, 0
        swap = _policy(again, agents=again.agents)
        swap.stagger(again.clock())
        assert drone not in swap.told, "told home as it arrives"
        duty = swap.forecast[drone]
        assert duty.depart_s is not None
        rounds = (duty.depart_s - duty.next_pass_s) / flown  # type: ignore[operator]
        assert rounds == pytest.approx(pat.period - 1, abs=0.05)  # at its slot's next pass
    finally:
        again.close()
    stand.db = Database(stand.db_path)  # for the fixture's close


def test_a_restarted_ocu_times_a_launch_on_the_delays_launches_have_shown(
    stand: Stand,
) -> None:
    """A launch reaches i^1 later than the model by its preparation, arming and climb: the
    median delay measured is what relaunches are timed on. A restarted OCU had none: the
    soak's swap due after its restart left 60 s late, and was taken to be at i^1 as it
    launched. The delays are kept across a restart."""
    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    phases = stand.queue.phases
    home = waypoint_table(stand.planbook.mission.plan).low_seq(0)
    af = stand.fleet.airframes[stand.bindings.sysid_of(0)]
    nominal = float(stand.planbook.mission.schedule.round_s[0])
    t = T0
    for late in (40.0, 60.0, 50.0):  # three launches of one airframe, each late
        phases.launched(0, af.sysid, t, 30.0)
        phases.on_reached(WaypointReached(af, home, t + 30.0 + late))
        t += 2 * nominal
    assert phases.delay_m() == pytest.approx(55.0)  # (the first is no sample: start-up)
    phases._saved_at = -math.inf
    phases._save(t)
    again = _phases(stand, 1.0)
    assert again.fly_wall(30.0) == pytest.approx(30.0 + 55.0)  # (x1: mission = wall seconds)
    again.launched(0, af.sysid, t, 30.0)  # a swap launched after the restart
    assert again.arrival(0, t + 1.0) == pytest.approx(t + 30.0 + 55.0)


def test_a_restarted_ocu_reads_the_epoch_as_the_clock_that_saw_it(stand: Stand) -> None:
    """A drone's first pass is counted from the schedule's epoch (a wall instant). A restarted
    mission clock maps only its own span; the epoch, from before it, read at its rate now
    (x10) for a launch-all flown at x5 was 0.75 rounds off, and a first pass after the restart
    got an index off its own. The epoch's mission time is kept as the first clock read it."""

    def heard(clock: MissionClock, t0: float, t1: float, rate: float, boot0: float) -> float:
        for i in range(int((t1 - t0) / 0.25)):
            clock.heard(1, boot0 + rate * 0.25 * i, t0 + 0.25 * i)
        return boot0 + rate * (t1 - t0)

    def phases(clock: MissionClock) -> Phases:
        return _phases(stand, 10.0, clock)

    first = MissionClock(10.0)
    boot = heard(first, T0 - 10.0, T0 + 100.0, 5.0, 100.0)  # the launch-all flown at x5
    stand.db.set_meta("epoch", str(T0))
    before = phases(first)
    when = T0 + 600.0
    boot = heard(first, T0 + 100.0, when, 10.0, boot)  # then x10
    index = before.index_at(0, when)  # (a drone with no pass yet: from the epoch)
    epoch_m = first.at(T0)
    before._saved_at = -math.inf
    before._save(when)
    after = MissionClock(10.0)
    after.restore(first.state())
    heard(after, when + 5.0, when + 40.0, 10.0, boot + 50.0)  # carried on at x10
    assert after.continuous
    restarted = phases(after)
    assert restarted.index_at(0, when) == index
    nominal = float(stand.planbook.mission.schedule.round_s[0])
    off = (after.at(T0) - epoch_m) / nominal  # read back at x10 instead
    assert abs(off) > 0.5, "the case must be one the rate alone gets wrong"


@pytest.mark.parametrize("scale", [6.0, 20.0])
def test_the_stagger_plans_the_same_at_any_speedup(tmp_path: Path, scale: float) -> None:
    """The stagger plans on the wall clock; the shared passes that judge two neighbours'
    windows are the plan's mission seconds. Unscaled, a swarm at x6 was judged six times off:
    neighbours were let leave together (the soak's vertices waited 1.7 rounds) and others kept
    apart for nothing. The same swarm at x1 and at a speedup is told the same."""

    def told(at_scale: float) -> tuple[list[int], dict[int, float | None]]:
        stand = Stand(tmp_path / f"s{at_scale}.sqlite", load_mission(SOAK20))
        try:
            stand.on_pads()
            stand.queue.time_scale = at_scale
            stand.db.set_meta("epoch", str(T0))
            stand.now[0] = T0 + 5000.0 / at_scale
            policy = _policy(stand)
            for d in stand.bindings.drones():  # all due home within a round or two
                _on_cycle(stand, d, 0.80 - 0.011 * d, 0.18, 0.42, rounds=2)
                ago = (37.0 * d) % 600.0  # mission seconds since its last pass
                stand.queue.phases.passes[d] = Pass(stand.clock() - ago / at_scale)
            policy.stagger(stand.clock())
            when = {
                d: None if x.depart_s is None else round((x.depart_s - stand.clock()) * at_scale, 3)
                for d, x in policy.forecast.items()
            }
            return sorted(policy.told), when
        finally:
            stand.close()

    at_one, at_speed = told(1.0), told(scale)
    assert at_one[0], "the case must tell someone home early"
    assert at_speed == at_one


@pytest.mark.parametrize(
    ("since", "leg", "rounds_ahead"),
    [
        (1.06, 0, (0.0, 0.2)),  # a slow round, on its leg to i^1: the pass is the one at hand
        (0.97, 0, (0.0, 0.2)),  # a fast one: the same
        (0.02, 0, (0.9, 1.1)),  # the leg to i^1 still reported just after the pass: a round
        (0.05, 1, (0.9, 1.1)),  # just past i^1, on its next leg: a round
        (1.50, -1, (0.25, 0.75)),  # a pass not reported (a lossy link), half way round: next
    ],
)
def test_the_next_pass_is_the_one_the_drones_leg_leads_to(
    stand: Stand, since: float, leg: int, rounds_ahead: tuple[float, float]
) -> None:
    """A round flown slower than the one counted (wind; a first round timed on the model)
    passes the counted instant before its drone reaches i^1. Counted on the clock alone, that
    pass was taken as flown and the next one a round later: the soak's drone 14 was told to land
    "in 608 s", landed at the pass 10 s away, and its neighbour was away too. The leg its agent
    reports says which pass is next; a report that cannot be (the leg to i^1 heard just after
    the pass) does not override the clock."""
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.queue.time_scale = 1.0
    plan = stand.planbook.mission.plan
    cell, i = plan.cell_of(0)
    route = cell.cycle(i)
    table = waypoint_table(plan)
    w = route[len(route) // 2 if leg < 0 else leg]
    seq = table.low_seq(w.vertex) if int(w.level) == 1 else table.high_seq(w.vertex)
    t = float(stand.planbook.mission.schedule.round_s[0])
    now = stand.clock()
    stand.queue.phases.passes[0] = Pass(now - since * t)
    got = stand.queue.phases.next_pass(0, now, heading_to=seq)
    assert got is not None
    assert rounds_ahead[0] * t <= got - now <= rounds_ahead[1] * t
    # the clock alone counts the late pass as flown
    alone = stand.queue.phases.next_pass(0, now)
    assert alone is not None
    if since > 1.0 and leg == 0:
        assert alone - now > 0.8 * t


def test_the_stagger_plans_a_late_drone_home_at_the_pass_at_hand(stand: Stand) -> None:
    """The stagger reads each flying drone's leg: the departure it plans for a drone told
    home is the pass its STOP lands it at."""
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.queue.time_scale = 1.0
    stand.db.set_meta("epoch", str(T0))
    stand.now[0] = T0 + 5000.0
    policy = _policy(stand)
    plan = stand.planbook.mission.plan
    t = float(stand.planbook.mission.schedule.round_s[0])
    for d in stand.bindings.drones():
        _on_cycle(stand, d, 0.90, 0.1, 0.3, rounds=2)
    stand.queue.phases.passes[0] = Pass(stand.clock() - 1.05 * t)
    a = stand.fleet.airframes[stand.bindings.sysid_of(0)].agent
    cell, i = plan.cell_of(0)
    a.leg_to = waypoint_table(plan).low_seq(cell.cycle(i)[0].vertex)
    duty = policy.duties(stand.clock())[0]
    assert duty.next_pass_s is not None
    assert 0.0 <= duty.next_pass_s - stand.clock() <= 0.2 * t


def _soak20_at_epoch(tmp_path: Path) -> Stand:
    """soak20's stand, every airframe on its pad, x1, the schedule's epoch at T0."""
    stand = Stand(tmp_path / "p.sqlite", load_mission(SOAK20))
    stand.on_pads()
    stand.queue.time_scale = 1.0
    stand.db.set_meta("epoch", str(T0))
    return stand


def test_the_pattern_ends_a_first_sortie_at_its_first_pass_as_the_advisor_flies_it(
    tmp_path: Path,
) -> None:
    """The rotation's pattern has each drone leave at passes of its slot. A drone whose slot
    is its first pass (index 0) is told on its way out, so that it turns home there and a
    charged airframe flies the ID's first whole sortie from the next pass — as the advisor
    flies it (ocu.planning.endurance). Judged only once at i^1, such a drone could leave no
    earlier than its second pass, off its slot: the soak's drones 5 and 10 left at their
    third, and the spares that took over were told home after one round. On its way out its
    agent has no energy figures yet: the airframe profile's stand in."""
    from ocu.planning.endurance import cell_pattern

    stand = _soak20_at_epoch(tmp_path)
    try:
        mission = stand.planbook.mission
        slots = {s.drone: s for s in mission.schedule.slots}
        for d in stand.bindings.drones():  # each launched to reach i^1 at its phase
            s = slots[d]
            stand.queue.phases.launched(
                d, stand.bindings.sysid_of(d), T0 + s.cycle_start_s - s.access_s, s.access_s
            )
            stand.heard(d, AgentState.TAKING_OFF)
            a = stand.fleet.airframes[stand.bindings.sysid_of(d)].agent
            # (its agent has no figures before its first decision, at i^1: the profile's)
            a.energy_left, a.energy_round, a.energy_need, a.rounds = 0.99, None, None, 0
        first = min(s.cycle_start_s for s in slots.values())
        stand.now[0] = T0 + first - 1.0  # before anyone is at i^1
        policy = _policy(stand)
        longest = policy._shortest_sortie(stand.clock())
        pat = cell_pattern(mission.plan, mission.schedule, 0, longest)
        assert pat is not None and pat.period == longest + 1
        at_first = {d for d, c in pat.slot.items() if c == 0}
        assert at_first, "the case must have drones whose slot is their first pass"
        policy.stagger(stand.clock())
        assert set(policy.told) == at_first
        for d in at_first:  # each planned home at its first pass, as its launch forecasts it
            duty = policy.forecast[d]
            assert duty.depart_s == pytest.approx(T0 + slots[d].cycle_start_s, abs=1e-3)
    finally:
        stand.close()


@pytest.mark.parametrize("passed", [False, True])
def test_a_replacement_for_a_lost_drone_told_home_is_judged_anew(
    tmp_path: Path, passed: bool
) -> None:
    """A drone told to turn home at its first pass is lost (on its way out, or just after that
    pass); the spare that replaces it is another airframe, never told, on its way out to its
    slot's pass. Kept as told (the ID's, not the airframe's), the stagger took the replacement
    to be leaving at every pass and sent it nothing; and once its ID had a pass, a launch on
    its way out was not the stagger's at all. Both ways the soak's drone 16 flew past its slot
    to an energy landing at its neighbour's slot, and the vertices they share waited 1.3-1.7
    rounds. Judged anew on its way out, it is told at its slot's pass, and the STOP goes to
    it."""
    from ocu.bus import WaypointReached
    from ocu.planning.endurance import cell_pattern
    from ocu.planning.waypoint_table import waypoint_table

    stand = _soak20_at_epoch(tmp_path)
    try:
        mission = stand.planbook.mission
        slots = {s.drone: s for s in mission.schedule.slots}

        def launch(d: int, at_index: int) -> None:
            """Airframe of ``d`` launched to reach i^1 at its pass ``at_index``."""
            s, sysid = slots[d], stand.bindings.sysid_of(d)
            arrive = T0 + s.cycle_start_s + at_index * float(mission.schedule.round_s[d])
            stand.queue.phases.launched(d, sysid, arrive - s.access_s, s.access_s)
            stand.heard(d, AgentState.TAKING_OFF)
            a = stand.fleet.airframes[sysid].agent
            a.energy_left, a.energy_round, a.energy_need, a.rounds = 0.99, None, None, 0

        for d in stand.bindings.drones():
            launch(d, 0)
        stand.now[0] = T0 + min(s.cycle_start_s for s in slots.values()) - 1.0
        policy = _policy(stand, agents=stand.agents)
        pat = cell_pattern(mission.plan, mission.schedule, 0, policy._shortest_sortie(T0))
        assert pat is not None
        lost = min(d for d, c in pat.slot.items() if c == 0)
        policy.stagger(stand.clock())
        assert lost in policy.told
        stops = [a for _, name, a in stand.pool.calls if name == "_stop_one" and a == (lost,)]
        assert len(stops) == 1
        old = stand.bindings.sysid_of(lost)
        if passed:  # it reached i^1 before the STOP took it home: its ID has a pass
            home = waypoint_table(mission.plan).low_seq(lost)
            at = T0 + slots[lost].cycle_start_s
            stand.queue.phases.on_reached(WaypointReached(stand.fleet.airframes[old], home, at))
            assert stand.queue.phases.last(lost) is not None
        stand.fleet.airframes[old].lost = True
        spare = Airframe(sysid=99, first_seen=stand.clock())
        stand.fleet.airframes[99] = spare
        stand.bindings.bind(lost, 99)  # the replacement, due at the ID's next slot pass
        launch(lost, pat.period)
        t = float(mission.schedule.round_s[lost])
        stand.now[0] = T0 + slots[lost].cycle_start_s + (pat.period - 0.5) * t
        duty = policy.duties(stand.clock())[lost]
        assert not duty.told, "the replacement is not the airframe that was told"
        policy.stagger(stand.clock())
        assert policy.told[lost][1] == 99
        stops = [a for _, name, a in stand.pool.calls if name == "_stop_one" and a == (lost,)]
        assert len(stops) == 2, "the replacement is told itself"
    finally:
        stand.close()


def test_a_restarted_ocu_counts_on_with_the_vehicles_clocks_before_it_measures_a_rate(
    stand: Stand,
) -> None:
    """Right after a restart the OCU has measured no rate yet: the wall time since a drone's
    last pass, at the configured x20 for the x5 flown, counted its first pass after the
    restart rounds too many, and the pattern sent it home off its slot (the soak's drones 4
    and 9, 13 s after the OCU was killed). The vehicles' clocks carried on: with their offsets
    kept, the mission time since is theirs."""
    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    plan = stand.planbook.mission.plan
    nominal = float(stand.planbook.mission.schedule.round_s[0])
    af = stand.fleet.airframes[stand.bindings.sysid_of(0)]
    home = waypoint_table(plan).low_seq(0)
    wall_round = nominal / 5.0

    def heard(clock: MissionClock, t0: float, t1: float) -> None:
        for i in range(int((t1 - t0) / 0.25)):
            wall = t0 + 0.25 * i
            clock.heard(1, 100.0 + 5.0 * (wall - (T0 - 100.0)), wall)

    def phases(clock: MissionClock) -> Phases:
        return _phases(stand, 20.0, clock)

    before = MissionClock(20.0)
    heard(before, T0 - 100.0, T0 + wall_round + 1.0)
    first = phases(before)
    first.on_reached(WaypointReached(af, home, T0))
    index = first.last(0).index  # type: ignore[union-attr]
    first.on_reached(WaypointReached(af, home, T0 + wall_round))
    first._saved_at = -math.inf
    first._save(T0 + wall_round)
    # killed; restarted two rounds later, its vehicles heard for 2 s: no rate measured yet
    after = MissionClock(20.0)
    again = phases(after)
    at = T0 + 3.0 * wall_round
    heard(after, at - 2.0, at)
    assert not after.measured
    again.on_reached(WaypointReached(af, home, at))
    assert again.last(0).index == index + 3  # type: ignore[union-attr]


def test_the_id_away_longest_takes_the_first_spare_charged(stand: Stand) -> None:
    """Two IDs wait on their pads for a charged airframe; the one that left its cycle first
    gets the first spare charged. Served in drone order, the soak's drone 16 waited 2.45 rounds
    on its own airframe while spares charged meanwhile went to IDs that had left after it."""
    stand.on_pads()
    policy = RechargePolicy(
        queue=stand.queue, bindings=stand.bindings, planbook=stand.planbook, db=stand.db,
        events=stand.events, site=stand.site, recharger=Recharger(), pool=stand.pool,
        persistent=True, fleet=stand.fleet,
    )  # fmt: skip
    now = stand.clock()
    for d, ago in ((1, 10.0), (3, 300.0)):  # drone 3 left first, drone 1 just now
        stand.heard(d, AgentState.LANDED)
        stand.fleet.airframes[stand.bindings.sysid_of(d)].battery_pct = 30
        policy.left_at[d] = now - ago
    import time

    pad = stand.planbook.mission.plan.pads_geodetic()[0]
    spare = Airframe(sysid=99, first_seen=now)  # charged, at the site (not on a drone's pad)
    spare.lat, spare.lon, spare.gps_fix = float(pad[0]) - 0.001, float(pad[1]), 3
    spare.alt_rel_m, spare.battery_pct, spare.last_seen = 0.0, 100, now
    spare.agent.state, spare.agent.last_seen = AgentState.IDLE, time.time()
    stand.fleet.airframes[99] = spare
    policy.tick()
    assert {d: s for d, (s, _) in policy._bringing.items()} == {3: 99}


def test_a_pass_kept_across_a_restart_in_another_mission_time_loses_its_mission_time(
    stand: Stand,
) -> None:
    """A drone's pass from before a restart keeps its mission time only while the restarted
    clock reads the same mission time (the vehicles' offsets carried on): read on a fresh
    clock, a later restart would count on from a time of another base."""
    import json

    from ocu.service.phases import PASSES_META

    stand.db.set_meta(PASSES_META, json.dumps({"0": [T0, 7, 600.0, 5.0e9], "1": [T0, 3, None]}))
    fresh = MissionClock(10.0)  # nothing kept: a new base
    phases = _phases(stand, 10.0, fresh)
    for i in range(8):
        fresh.heard(1, 50.0 + i, T0 + 10.0 + 0.25 * i)
    assert not fresh.continuous
    phases._save(T0 + 20.0)
    kept = json.loads(stand.db.get_meta(PASSES_META) or "{}")
    assert kept == {"0": [T0, 7, 600.0, None], "1": [T0, 3, None, None]}


def test_a_launch_ready_a_little_past_its_phase_leaves_at_once_and_the_next_takes_it_back(
    stand: Stand,
) -> None:
    """An airframe charged a few seconds after the instant that puts its ID back at its phase
    waited a whole round for the next (the 8-hour soak: six swaps, their vertices 1.57 rounds
    without a visit). Found at most LATE_SHARE of a round past it, it leaves at once, that
    much behind; the ID's next launch is timed on its phase again, so lags do not add up; and
    a restarted OCU knows the lag."""
    from ocu.bus import WaypointReached
    from ocu.planning.waypoint_table import waypoint_table

    stand.on_pads()
    stand.db.set_meta("epoch", str(T0))
    phases = _phases(stand, 1.0)  # (x1: mission seconds are wall seconds)
    home = waypoint_table(stand.planbook.mission.plan).low_seq(0)
    af = stand.fleet.airframes[stand.bindings.sysid_of(0)]
    t = float(stand.planbook.mission.schedule.round_s[0])
    access = 30.0
    last = T0 + 1000.0
    for at in (last - t, last):  # the ID on its cycle, its round measured; it left at ``last``
        phases.on_reached(WaypointReached(af, home, at))
    on_time = last + t - access  # the launch instant that has it at i^1 a round on
    assert phases.next_launch(0, on_time - 5.0, access_s=access) - on_time == pytest.approx(0.0)
    assert phases.behind_s(0) == 0.0
    # ready 20 s past it: it leaves now, not a round later
    now = on_time + 20.0
    assert phases.next_launch(0, now, access_s=access) == now
    assert phases.behind_s(0) == pytest.approx(20.0)
    # ready more than LATE_SHARE of a round past it: a round later, at its phase
    far = on_time + LATE_SHARE * t + 5.0
    assert phases.next_launch(0, far, access_s=access) - on_time == pytest.approx(t)
    # it left 20 s late: at i^1 20 s behind its phase, which its passes keep
    phases.next_launch(0, now, access_s=access)
    phases.launched(0, af.sysid, now, access)
    phases.on_reached(WaypointReached(af, home, now + access))
    assert phases.lag(0) == pytest.approx(20.0)
    phases.on_reached(WaypointReached(af, home, now + access + t))
    assert phases.round_m(0) == pytest.approx(t)
    assert _phases(stand, 1.0).lag(0) == pytest.approx(20.0)  # (kept for a restarted OCU)
    # the next swap, timed well ahead, reaches i^1 on its phase: not 20 s behind it
    nxt = phases.next_launch(0, now + access + t + 100.0, access_s=access)
    assert nxt + access - last == pytest.approx(3 * t)
    phases.launched(0, af.sysid, nxt, access)
    phases.on_reached(WaypointReached(af, home, nxt + access))
    assert phases.lag(0) == pytest.approx(0.0, abs=1e-6)
    # a new plan forgets the phases: a relaunch then is timed on the schedule, not "behind"
    assert phases.next_launch(0, nxt + access + t + 20.0, access_s=access) == pytest.approx(
        nxt + access + t + 20.0
    )
    assert phases.behind_s(0) > 0.0
    phases.on_plan(PlanChanged(stand.planbook.mission, "new"))
    assert phases.behind_s(0) == 0.0
    phases.next_launch(0, nxt + access + t + 20.0, access_s=access)
    assert phases.behind_s(0) == 0.0
