"""The swarm's own clock: mission seconds as the vehicles fly them, read from their telemetry.

A phase is kept in *mission* seconds, not wall seconds: a round of the plan is a number of
flown seconds, and a relaunch must reach i^1 a whole number of those after the ID last passed
there. On real drones at x1 the two clocks agree. A stand-in (or ArduCopter SITL) at a speedup
runs as fast as its CPU allows: on a busy machine it fell from x20 to x14 and back, the OCU's
wall-clock figures of a round went stale within the round, and a swap spare reached i^1 half a
round early — two airframes of one ID, which the certificate does not separate.

So mission time is read from every vehicle's ``time_boot_ms`` (GLOBAL_POSITION_INT):

- each vehicle's clock, plus an offset fixed when it is first heard (vehicles boot at
  different times), is a reading of mission time; the clock is re-anchored on those readings
  (their median, each carried on from when it arrived) every :data:`KNOT_S`, so errors do not
  add up over hours;
- the **rate** (mission seconds per wall second) is the median of each vehicle's latest
  sample: how far its clock advanced over at least :data:`SAMPLE_S` wall seconds;
- a past wall instant maps to the mission time it had then (the anchors are kept); an instant
  ahead is reached at the rate now (:meth:`MissionClock.wall_of`, asked again as it moves).

Until any vehicle is heard, the configured speedup stands in for the rate.
"""

from __future__ import annotations

import bisect
import statistics
import threading
from dataclasses import dataclass

SAMPLE_S = 2.0  #: a vehicle's rate sample spans at least this many wall seconds
KNOT_S = 0.5  #: the clock is re-anchored on the vehicles' readings this often (wall s)
STALE_S = 10.0  #: a vehicle not heard for this long no longer counts
KNOTS_KEPT = 400_000  #: anchors remembered (two a second: two days)
MAX_RATE = 10_000.0  #: a sample faster than this (a clock jump) is not a rate
REBOOT_S = 5.0  #: a clock this far behind its last reading has restarted (less: a late message)


@dataclass(slots=True)
class _Vehicle:
    boot: float  #: its clock's last reading (s since its boot)
    wall: float  #: when that reading arrived
    offset: float  #: mission time minus its clock
    ref_boot: float  #: where its current rate sample began: its clock,
    ref_wall: float  #: ... and the wall clock
    rate: float | None = None  #: its latest rate sample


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

    @property
    def scale(self) -> float:
        return self._scale

    @scale.setter
    def scale(self, scale: float) -> None:
        """The configured speedup (while nothing is measured, the rate)."""
        self._scale = scale
        if not self._measured:
            self._rate = scale

    @property
    def rate(self) -> float:
        """Mission seconds per wall second now."""
        return self._rate

    @property
    def measured(self) -> bool:
        return self._measured

    def heard(self, sysid: int, boot_s: float, wall: float) -> None:
        """A vehicle's clock read ``boot_s`` seconds since its boot at ``wall`` (called for
        every position message: the common case returns at once, without the lock)."""
        v = self._vehicles.get(sysid)
        if v is not None and boot_s >= v.boot - REBOOT_S and wall >= v.wall:
            if boot_s < v.boot:
                return  # a late message (reordered or duplicated on its link): older news
            v.boot, v.wall = boot_s, wall
            if wall - v.ref_wall < SAMPLE_S and wall < self._next_anchor:
                return
        with self._lock:
            if v is None or v.boot != boot_s or v.wall != wall:  # new, or its clock restarted
                self._vehicles[sysid] = _Vehicle(
                    boot_s, wall, self._at(wall) - boot_s, boot_s, wall
                )
                return
            span = wall - v.ref_wall
            if span >= SAMPLE_S:
                rate = (boot_s - v.ref_boot) / span
                v.ref_boot, v.ref_wall = boot_s, wall
                if 0.0 < rate < MAX_RATE:
                    v.rate = rate
                else:  # stood still (paused, a replay) or jumped: no rate; read anew
                    v.rate = None
                    v.offset = self._at(wall) - boot_s
            if wall >= self._next_anchor:
                self._next_anchor = wall + KNOT_S
                self._anchor(wall)

    def _anchor(self, wall: float) -> None:
        live = [v for v in self._vehicles.values() if wall - v.wall <= STALE_S]
        rates = [v.rate for v in live if v.rate is not None]
        if not rates:
            return
        self._rate = statistics.median(rates)
        self._measured = True
        here = statistics.median(v.boot + v.offset + self._rate * (wall - v.wall) for v in live)
        here = max(here, self._mission[-1])  # (never backwards)
        self._walls.append(wall)
        self._mission.append(here)
        if len(self._walls) > KNOTS_KEPT:
            del self._walls[: KNOTS_KEPT // 2], self._mission[: KNOTS_KEPT // 2]

    def _at(self, wall: float) -> float:
        i = bisect.bisect_right(self._walls, wall) - 1
        if i < 0:
            i = 0
        if i == len(self._walls) - 1:
            return self._mission[i] + self._rate * (wall - self._walls[i])
        w0, w1 = self._walls[i], self._walls[i + 1]
        m0, m1 = self._mission[i], self._mission[i + 1]
        return m0 + (m1 - m0) * (wall - w0) / (w1 - w0) if w1 > w0 else m0

    def at(self, wall: float) -> float:
        """Mission time at a wall instant (past: as it was then; ahead: at the rate now)."""
        with self._lock:
            return self._at(wall)

    def wall_of(self, mission: float, now: float) -> float:
        """The wall instant mission time ``mission`` is reached, from ``now`` at the rate now."""
        with self._lock:
            return now + (mission - self._at(now)) / self._rate

    def wall_s(self, mission_s: float) -> float:
        """A span of mission seconds in wall seconds, at the rate now."""
        return mission_s / self._rate
