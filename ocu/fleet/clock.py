"""The swarm's own clock: mission seconds as the vehicles fly them, read from their telemetry.

A phase is kept in *mission* seconds, not wall seconds: a round of the plan is a number of
flown seconds, and a relaunch must reach i^1 a whole number of those after the ID last passed
there. On real drones at x1 the two clocks agree. A stand-in (or ArduCopter SITL) at a speedup
runs as fast as its CPU allows: on a busy machine it fell from x20 to x14 and back, the OCU's
wall-clock figures of a round went stale within the round, and a swap spare reached i^1 half a
round early — two airframes of one ID, which the certificate does not separate.

So mission time is read from every vehicle's ``time_boot_ms`` (GLOBAL_POSITION_INT). A message
is only ever *late*: the radio, the OCU's own queue (a busy OCU reads its sockets seconds
behind) delay it, and nothing makes it early. So of each vehicle's readings in a window of
:data:`WINDOW_S`, the one that is furthest ahead (its clock minus the rate times its arrival)
is the least late, and it stands for the vehicle:

- the **rate** (mission seconds per wall second) is the median over the vehicles of the slope
  between their least-late readings :data:`RATE_WINDOWS` windows apart;
- each vehicle's clock, plus an offset fixed when it is first heard (vehicles boot at
  different times), carried on from its newest reading at that rate, is a reading of mission
  time (in a burst read late, the newest message is the least late); the clock is
  re-anchored on their median every :data:`KNOT_S`, so errors do not add up over hours;
- a past wall instant maps to the mission time it had then (the anchors are kept; one from
  before a restart's first anchor, at the rate); an instant ahead is reached at the rate now
  (:meth:`MissionClock.wall_of`, asked again as it moves).

Until any vehicle is heard, the configured speedup stands in for the rate. (A rate taken from
each vehicle's last two readings instead followed the OCU's reading stalls: x2.2 for a stand-in
at x6, and a drone of the 8-hour soak was told its next pass was 2.6 rounds away.)

Mission time survives a restart of the OCU: the vehicles' clocks did not restart, so the
offsets kept (:meth:`MissionClock.state`, :meth:`MissionClock.restore`) read the same mission
time from them again — a vehicle that rebooted meanwhile (its reading behind the time kept)
gets a new offset. (Counted on the wall clock at a rate not yet measured, x10 configured for
x5 flown, the first passes after a restart were counted a round too many, and the pattern sent
their drones home a round off their slots.)
"""

from __future__ import annotations

import bisect
import statistics
import threading
from collections import deque
from dataclasses import dataclass, field

WINDOW_S = 4.0  #: a vehicle's least-late reading is kept per window of this many wall seconds
RATE_WINDOWS = 3  #: the rate's slope spans this many windows
KNOT_S = 0.5  #: the clock is re-anchored on the vehicles' readings this often (wall s)
STALE_S = 15.0  #: a vehicle not heard for this long no longer counts
KNOTS_KEPT = 400_000  #: anchors remembered (two a second: two days)
MAX_RATE = 10_000.0  #: a slope steeper than this (a clock jump) is not a rate
#: a clock this many wall seconds (at the rate) behind its last reading has restarted (less
#: is a late message: a reordering link, or an OCU reading its sockets behind), and one that
#: far ahead of where it can be jumped: either way its offset is taken anew
LATE_S = 30.0


@dataclass(slots=True)
class _Vehicle:
    offset: float  #: mission time minus its clock
    boot: float  #: its clock's last reading (s since its boot)
    wall: float  #: when that reading arrived
    start: float  #: wall start of its current window
    best: tuple[float, float]  #: the current window's least-late reading (boot, wall)
    lead: float  #: ... and how far ahead it is (boot - rate x wall)
    #: the least-late readings of the windows closed (newest last)
    closed: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=8))
    rate: float | None = None  #: its latest slope


class MissionClock:
    def __init__(self, scale: float = 1.0) -> None:
        self._lock = threading.Lock()
        self._scale = scale  #: mission seconds per wall second until measured
        self._vehicles: dict[int, _Vehicle] = {}
        #: anchors (wall, mission); from the last one on, mission time runs at ``_rate``
        self._walls: list[float] = [0.0]
        self._mission: list[float] = [0.0]
        self._rate = scale
        self._measured = False
        self._next_anchor = -1e300  #: wall of the next re-anchoring
        #: sysid -> its offset before a restart, and the mission time then (see restore)
        self._restored: dict[int, float] = {}
        self._restored_at = (0.0, 0.0)  #: (wall, mission) when that state was kept
        self.continuous = False  #: mission time carried on from before a restart
        self._rate_kept = False  #: the rate kept before a restart stands in until measured
        self._since: float | None = None  #: wall instant the first vehicle was heard

    @property
    def scale(self) -> float:
        return self._scale

    @scale.setter
    def scale(self, scale: float) -> None:
        """The configured speedup (while nothing is measured, the rate)."""
        self._scale = scale
        if not self._measured and not self._rate_kept:
            self._rate = scale

    @property
    def rate(self) -> float:
        """Mission seconds per wall second now."""
        return self._rate

    @property
    def measured(self) -> bool:
        return self._measured

    @property
    def reading(self) -> bool:
        """Is mission time read from vehicles (heard at least once), not the configured base?"""
        return bool(self._vehicles)

    def heard(self, sysid: int, boot_s: float, wall: float) -> None:
        """A vehicle's clock read ``boot_s`` seconds since its boot at ``wall`` (called for
        every position message: the common case takes no lock)."""
        v = self._vehicles.get(sysid)
        slack = LATE_S * self._rate
        if (
            v is not None and wall >= v.wall
            and v.boot - slack <= boot_s <= v.boot + (wall - v.wall) * self._rate * 2.0 + slack
        ):  # fmt: skip
            if boot_s < v.boot:
                return  # a late message (reordered or duplicated on its link): older news
            v.boot, v.wall = boot_s, wall
            lead = boot_s - self._rate * wall
            if lead > v.lead:
                v.best, v.lead = (boot_s, wall), lead
            if wall - v.start < WINDOW_S and wall < self._next_anchor:
                return
        with self._lock:
            if v is None or v.boot != boot_s or v.wall != wall:  # new, or its clock restarted
                offset = self._restored.pop(sysid, None) if v is None else None
                if offset is not None and not self._carries_on(boot_s + offset, wall):
                    offset = None  # (it rebooted while the OCU was down)
                if self._since is None:
                    self._since = wall
                if offset is not None and not self._vehicles:  # the first: the base again
                    self._walls, self._mission = [wall], [boot_s + offset]
                    self.continuous = True
                self._vehicles[sysid] = _Vehicle(
                    self._at(wall) - boot_s if offset is None else offset, boot_s, wall, wall,
                    (boot_s, wall), boot_s - self._rate * wall,
                )  # fmt: skip
                return
            if wall - v.start >= WINDOW_S:
                self._close(v, wall)
            if wall >= self._next_anchor:
                self._next_anchor = wall + KNOT_S
                self._anchor(wall)

    def _close(self, v: _Vehicle, wall: float) -> None:
        """The vehicle's window ends: its least-late reading is kept, its slope taken."""
        v.closed.append(v.best)
        if len(v.closed) > RATE_WINDOWS:
            (b0, w0), (b1, w1) = v.closed[-1 - RATE_WINDOWS], v.closed[-1]
            rate = (b1 - b0) / (w1 - w0) if w1 > w0 else 0.0
            v.rate = rate if 0.0 < rate < MAX_RATE else None
        v.start = wall
        v.best, v.lead = (v.boot, v.wall), v.boot - self._rate * v.wall

    def _reading(self, v: _Vehicle, wall: float) -> float:
        """The vehicle's mission time at ``wall``, carried on from its newest reading (carried
        on from an older, less late one, a rate just fallen ran it ahead for minutes)."""
        return v.boot + v.offset + self._rate * (wall - v.wall)

    def _anchor(self, wall: float) -> None:
        live = [v for v in self._vehicles.values() if wall - v.wall <= STALE_S]
        if not live:
            return
        rates = [v.rate for v in live if v.rate is not None]
        if rates:
            self._rate = statistics.median(rates)
            self._measured = True
        # (anchored on the readings from the first: until a rate is measured the configured
        # speedup only carries them on between two; run on it instead, mission time jumped
        # back at the first measurement, and a round across that read 136 s for 207)
        here = statistics.median(self._reading(v, wall) for v in live)
        here = max(here, self._mission[-1])  # (never backwards)
        self._walls.append(wall)
        self._mission.append(here)
        if len(self._walls) > KNOTS_KEPT:
            del self._walls[: KNOTS_KEPT // 2], self._mission[: KNOTS_KEPT // 2]

    def _at(self, wall: float) -> float:
        i = bisect.bisect_right(self._walls, wall) - 1
        if i < 0:  # before the first anchor (a restart's): at the rate, not its first slope
            return self._mission[0] + self._rate * (wall - self._walls[0])
        if i == len(self._walls) - 1:
            return self._mission[i] + self._rate * (wall - self._walls[i])
        w0, w1 = self._walls[i], self._walls[i + 1]
        m0, m1 = self._mission[i], self._mission[i + 1]
        return m0 + (m1 - m0) * (wall - w0) / (w1 - w0) if w1 > w0 else m0

    def _carries_on(self, mission: float, wall: float) -> bool:
        """Can a kept offset's reading be the mission time now: not behind the time kept, and
        ahead of it by no more than the wall time since at thrice the rate kept (a busy
        machine's speedup varies, not that much)?"""
        wall0, mission0 = self._restored_at
        live = [self._reading(v, v.wall) for v in self._vehicles.values()]
        if live:  # others carried on already: within LATE_S of them
            return abs(mission - statistics.median(live)) <= LATE_S * self._rate
        return mission0 <= mission <= mission0 + 3.0 * self._rate * max(wall - wall0, 0.0)

    def state(self) -> dict[str, object]:
        """What a restarted OCU needs to read the same mission time (:meth:`restore`)."""
        with self._lock:
            return {
                "offsets": {str(k): v.offset for k, v in self._vehicles.items()},
                "wall": self._walls[-1], "mission": self._mission[-1], "rate": self._rate,
                "measured": self._measured,
            }  # fmt: skip

    def restore(self, state: dict[str, object]) -> None:
        """Take up the mission time kept by :meth:`state` before a restart: each vehicle heard
        again reads it on with its offset, and the rate kept stands in until measured."""
        offsets = state.get("offsets")
        wall, mission, rate = state.get("wall"), state.get("mission"), state.get("rate")
        if not isinstance(offsets, dict) or not all(
            isinstance(x, int | float) for x in (wall, mission, rate)
        ):
            return  # (nothing kept, or from another version: a fresh base)
        with self._lock:
            if self._vehicles:
                return
            self._restored = {int(k): float(v) for k, v in offsets.items()}
            self._restored_at = (float(wall), float(mission))  # type: ignore[arg-type]
            if state.get("measured") and float(rate) > 0.0:  # type: ignore[arg-type]
                self._rate, self._rate_kept = float(rate), True  # type: ignore[arg-type]

    def at(self, wall: float) -> float:
        """Mission time at a wall instant (past: as it was then; ahead: at the rate now)."""
        with self._lock:
            return self._at(wall)

    def spans(self, wall: float) -> bool:
        """Does the clock map ``wall`` as it was: read from vehicles since before then and
        anchored since (not carried back from a restart, nor ahead at the rate now)?"""
        with self._lock:
            return self._since is not None and self._since <= wall <= self._walls[-1]

    def wall_of(self, mission: float, now: float) -> float:
        """The wall instant mission time ``mission`` is reached, from ``now`` at the rate now."""
        with self._lock:
            return now + (mission - self._at(now)) / self._rate

    def wall_s(self, mission_s: float) -> float:
        """A span of mission seconds in wall seconds, at the rate now."""
        return mission_s / self._rate
