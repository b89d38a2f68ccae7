"""The mission clock: mission time as the vehicles' own clocks (time_boot_ms) run it, however
the wall clock relates to it — a stand-in at x20 slowed to x14 by a busy machine, then fast
again — and through the fleet from real GLOBAL_POSITION_INT bytes."""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.fleet.clock import RATE_WINDOWS, WINDOW_S, MissionClock
from ocu.fleet.fleet import Fleet
from tests.ocu.test_fleet_expect import _heartbeat

#: (wall seconds, rate) stretches: a speedup that wanders, as a loaded stand-in's does
stretches = st.lists(st.tuples(st.floats(5.0, 60.0), st.floats(0.5, 40.0)), min_size=1, max_size=6)
SETTLED_S = (RATE_WINDOWS + 2) * WINDOW_S  #: into a stretch, its rate alone is measured


def _fly(
    clock: MissionClock, plan: list[tuple[float, float]], vehicles: int = 3,
    late: Callable[[float], float] = lambda wall: wall,
) -> list[tuple[float, float]]:  # fmt: skip
    """Feed ``vehicles`` clocks (booted at different mission times) running ``plan``, sent
    every 0.25 wall s and heard at ``late(sent)``; returns (wall, true mission time) sent."""
    wall, mission, out = 1000.0, 0.0, []
    heard: list[tuple[float, int, float]] = []
    for span, rate in plan:
        steps = int(span / 0.25)
        for _ in range(steps):
            wall += 0.25
            mission += 0.25 * rate
            heard += [(late(wall), v + 1, mission + 100.0 * v) for v in range(vehicles)]
            out.append((wall, mission))
    for at, sysid, boot in sorted(heard):
        clock.heard(sysid, boot, at)
    return out


@settings(max_examples=60, deadline=None)
@given(stretches)
def test_mission_time_follows_the_vehicles_rate_whatever_the_wall_clock_does(
    plan: list[tuple[float, float]],
) -> None:
    clock = MissionClock(scale=20.0)  # configured x20; the vehicles fly as the plan says
    truth = _fly(clock, plan)
    span, rate = plan[-1]
    if truth[-1][0] - truth[0][0] >= SETTLED_S:
        assert clock.measured, plan
    # the rate now is the last stretch's, once its readings alone make the slope
    if span >= SETTLED_S:
        assert math.isclose(clock.rate, rate, rel_tol=1e-6)
    # a mission-time span measured on the clock is the vehicles' span: anchored on their
    # readings, it does not drift with each change of rate (errors would add up over hours)
    ms = [clock.at(w) for w, _ in truth]
    assert all(b >= a for a, b in itertools.pairwise(ms))  # never runs backwards
    w0 = truth[0][0]
    first = next((i for i, (w, _) in enumerate(truth) if w - w0 >= SETTLED_S), None)
    if first is None:
        return
    change = max([abs(b[1] - a[1]) for a, b in itertools.pairwise(plan)] + [abs(plan[0][1] - 20.0)])
    for i in range(first, len(truth), 7):
        w, m = truth[i]
        # off by at most what a stale rate costs over two windows
        off = (clock.at(w) - clock.at(truth[first][0])) - (m - truth[first][1])
        assert abs(off) <= 4 * WINDOW_S * change + 1e-6, (i, off)
    if span >= SETTLED_S + 10.0:  # settled: it runs exactly as the vehicles' clocks do
        (wa, ma), (wb, mb) = truth[-41], truth[-1]
        # (a fall of rate overshoots by at most the drift bound, then stands until caught up)
        assert clock.at(wb) - clock.at(wa) == pytest.approx(
            mb - ma, abs=0.5 * rate + 4 * WINDOW_S * change
        )
    # a mission instant ahead is reached at the wall instant the rate now says
    now = truth[-1][0]
    ahead = clock.wall_of(clock.at(now) + 30.0 * clock.rate, now)
    assert math.isclose(ahead, now + 30.0, rel_tol=0, abs_tol=1e-6)
    assert math.isclose(clock.at(ahead), clock.at(now) + 30.0 * clock.rate, abs_tol=1e-6)


def test_an_ocu_that_reads_its_sockets_late_does_not_slow_the_clock() -> None:
    """Messages are only ever late: here the OCU stalls 1.5 s in every 5 (the messages sent
    meanwhile are all read at its end) and every one is 0-60 ms late besides. Taken from each
    vehicle's last readings the rate swung with the stalls (x2.2 for a stand-in at x6 in the
    8-hour soak); from the least-late readings it is the vehicles' own."""
    rng = random.Random(7)

    def late(sent: float) -> float:
        phase = sent % 5.0
        stalled = sent - phase + 1.5 if phase < 1.5 else sent
        return stalled + rng.uniform(0.0, 0.06)

    clock = MissionClock(scale=10.0)
    truth = _fly(clock, [(120.0, 6.0)], vehicles=20, late=late)
    assert clock.rate == pytest.approx(6.0, rel=0.01)
    (w0, m0), (w1, m1) = truth[len(truth) // 3], truth[-1]
    assert clock.at(w1) - clock.at(w0) == pytest.approx(m1 - m0, abs=0.5)


def test_a_steady_slow_stand_in_is_measured_at_its_own_rate() -> None:
    clock = MissionClock(scale=20.0)
    assert clock.rate == 20.0 and not clock.measured  # nothing heard: the configured speedup
    truth = _fly(clock, [(60.0, 14.0)])
    assert math.isclose(clock.rate, 14.0, rel_tol=1e-9)
    # from its first second on, before any rate was measured (run on the configured x20 until
    # then, mission time jumped back at the first measurement: a round across it read 136 s
    # for 207, and a swap spare came 0.3 of a round early)
    (w0, m0), (w1, m1) = truth[4], truth[-1]
    assert clock.at(w1) - clock.at(w0) == pytest.approx(m1 - m0, abs=0.25 * 20.0)
    assert math.isclose(clock.wall_s(140.0), 10.0, rel_tol=1e-9)


def test_a_late_message_is_older_news_not_a_reboot() -> None:
    """A lossy link reorders and duplicates: a position a little older than the last one
    heard is ignored (taken for a reboot it reset the vehicle's offset and its rate)."""
    clock = MissionClock(scale=20.0)
    truth = _fly(clock, [(20.0, 14.0)], vehicles=1)
    here = clock.at(truth[-1][0])
    clock.heard(1, truth[-1][1] - 2.0, truth[-1][0] + 0.1)  # a reading 2 s old, arriving now
    assert clock.rate == pytest.approx(14.0) and clock.at(truth[-1][0]) == pytest.approx(here)
    wall, mission = truth[-1][0], truth[-1][1]
    for _ in range(12):  # and it goes on reading the vehicle's clock as before
        wall, mission = wall + 0.25, mission + 3.5
        clock.heard(1, mission, wall)
    assert clock.at(wall) - here == pytest.approx(mission - truth[-1][1], abs=1e-6)


def test_a_rebooted_vehicle_or_a_clock_jump_does_not_move_mission_time() -> None:
    clock = MissionClock(scale=5.0)
    wall, boot = 1000.0, 500.0

    def fly(seconds: float) -> None:
        nonlocal wall, boot
        for _ in range(int(seconds / 0.25)):
            wall, boot = wall + 0.25, boot + 1.25
            clock.heard(1, boot, wall)

    fly(30.0)
    assert clock.measured and clock.rate == pytest.approx(5.0)
    before = clock.at(wall)
    boot = 3.0  # rebooted: its clock starts again
    fly(30.0)
    assert clock.at(wall) - before == pytest.approx(150.0, abs=2.0)
    assert clock.rate == pytest.approx(5.0)
    before = clock.at(wall)
    boot += 1e9  # its clock jumped: 5e8 mission s a wall second
    fly(30.0)
    assert clock.at(wall) - before == pytest.approx(150.0, abs=2.0)
    assert clock.rate == pytest.approx(5.0)


def _position(sysid: int, boot_ms: int) -> mavlink.MAVLink_message:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msg = mavlink.MAVLink_global_position_int_message(
        boot_ms, 400_000_000, -740_000_000, 10_000, 10_000, 0, 0, 0, 0
    )
    return mav.decode(bytearray(msg.pack(mav)))


def test_the_fleet_times_its_clock_on_each_vehicles_time_boot_ms() -> None:
    now = [1000.0]
    fleet = Fleet(lost_after_s=1e9, clock=lambda: now[0])
    fleet.handle(_heartbeat(1))
    boot = 0.0
    for _ in range(40):  # 20 wall s at x14
        now[0] += 0.5
        boot += 7.0
        fleet.handle(_position(1, int(boot * 1000)))
    assert fleet.mission_clock.measured
    assert math.isclose(fleet.mission_clock.rate, 14.0, rel_tol=1e-3)


def _hear(clock: MissionClock, boots: dict[int, float], rate: float, t0: float, t1: float) -> None:
    """Each vehicle's clock (reading ``boots[sysid]`` at wall ``t0``, running at ``rate``)
    heard every 0.25 wall s from ``t0`` to ``t1``."""
    for i in range(int((t1 - t0) / 0.25)):
        wall = t0 + 0.25 * i
        for sysid, boot in boots.items():
            clock.heard(sysid, boot + rate * (wall - t0), wall)


def test_mission_time_carries_on_across_a_restart_of_the_ocu() -> None:
    """The vehicles' clocks do not restart with the OCU: with their offsets kept, a restarted
    OCU reads the same mission time from them, and the rate kept stands in until it is
    measured again (the configured x10 for x5 flown counted the first passes after a restart
    a round too many)."""
    before = MissionClock(10.0)
    boots = {1: 500.0, 2: 80.0, 3: 1200.0}
    _hear(before, boots, 5.0, 1000.0, 1100.0)
    kept = before.state()
    at_kill = before.at(1100.0)
    after = MissionClock(10.0)
    after.restore(kept)
    after.scale = 10.0  # (the service sets the configured speedup: the kept rate stands)
    assert after.rate == pytest.approx(5.0, rel=0.01)
    # heard again 60 wall s later (300 mission s on), their clocks carried on
    _hear(after, {s: b + 5.0 * 160.0 for s, b in boots.items()}, 5.0, 1160.0, 1162.0)
    assert after.continuous
    assert after.at(1161.0) - at_kill == pytest.approx(5.0 * 61.0, abs=1.0)


def test_a_vehicle_rebooted_while_the_ocu_was_down_does_not_carry_the_time_on() -> None:
    before = MissionClock(10.0)
    _hear(before, {1: 500.0}, 5.0, 1000.0, 1100.0)
    after = MissionClock(10.0)
    after.restore(before.state())
    _hear(after, {1: 3.0}, 5.0, 1160.0, 1162.0)  # its clock restarted: 3 s since boot
    assert not after.continuous
    # and a fresh start (nothing kept) is not continuous either
    fresh = MissionClock(10.0)
    fresh.restore({})
    _hear(fresh, {1: 500.0}, 5.0, 1000.0, 1002.0)
    assert not fresh.continuous and fresh.rate == 10.0


def test_an_instant_before_a_restart_maps_at_the_rate_not_the_first_reading_slope() -> None:
    """A restarted clock's anchors start at its first reading; an instant from before (the
    schedule's epoch, a pass kept) is carried back at the rate. Carried back on the slope
    between its first two anchors, a first message read a second late (the backlog of an OCU
    starting) made that slope 3x the rate, and an instant 150 s back read 1 500 mission
    seconds off: the soak's first passes after a restart were counted rounds astray."""
    before = MissionClock(10.0)
    _hear(before, {1: 500.0}, 5.0, 1000.0, 1100.0)
    after = MissionClock(10.0)
    after.restore(before.state())
    after.heard(1, 500.0 + 5.0 * (1159.0 - 1000.0), 1160.0)  # sent at 1159, read at 1160
    _hear(after, {1: 500.0 + 5.0 * 160.5}, 5.0, 1160.5, 1170.0)  # then read as sent
    assert after.continuous
    # (off by the one late reading's 5 mission seconds, not by 150 s at a wrong slope)
    assert after.at(1010.0) == pytest.approx(before.at(1010.0), abs=5.0 + 0.5)
    assert not after.spans(1010.0) and after.spans(1165.0) and before.spans(1010.0)
    assert not after.spans(1200.0)  # (ahead of its last anchor: at the rate now, not yet read)
