"""Time division at the maintenance site (Algorithm 1, step 5): drones whose launch/landing
legs conflict (the certificate's ``access_conflicts``: too close for the separation when both
are on them) are never on those legs at once. A drone is on them while its agent is waiting
for GPS, arming, taking off, returning or landing, and for its access time after its launch
was sent (until its agent says it is up).

A launch from somewhere other than the drone's pad (a replacement where the spare stands, a
relaunch near the pad) flies a path of its own, up to L and level to i^1. It was measured
against every plan leg before it was allowed (:mod:`ocu.safety.launch_path`), so it cannot meet
a drone on its certified legs, but two such paths were measured against nothing: they are
time-divided with each other here, unless they clear the plan's requirement."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_rules import AgentState
from ocu.fleet.clock import MissionClock
from ocu.planning.geodesy import FloatArray
from ocu.safety.launch_path import LaunchPath, between_paths_m, path_segments
from ocu.service.drones import Drones
from ocu.service.planbook import PlanBook

ON_ACCESS = frozenset({
    AgentState.WAITING_GPS, AgentState.ARMING, AgentState.TAKING_OFF, AgentState.RETURNING,
    AgentState.LANDING,
})  # fmt: skip
CLIMBING = frozenset({AgentState.WAITING_GPS, AgentState.ARMING, AgentState.TAKING_OFF})
MARGIN_S = 1.0  #: wall seconds added to a launched drone's access time
UNHEARD_S = 30.0  #: wall seconds an unheard drone's own launch path is kept busy for


@dataclass(slots=True)
class _OffPad:
    """A launch flying its own path (not from its pad) and when it was seen at L."""

    path: LaunchPath
    segments: tuple[FloatArray, FloatArray]  #: its legs as they were when it left
    since: float  #: wall time the launch started (or the OCU restarted under it)
    up_at: float | None = None  #: wall time its agent was first heard flying (at L)


class AccessLegs:
    def __init__(
        self, planbook: PlanBook, drones: Drones, time_scale: float,
        clock: MissionClock | None = None,
    ) -> None:  # fmt: skip
        self.planbook, self.drones = planbook, drones
        #: mission time as the vehicles fly it: a leg of a stand-in slowed down takes longer
        self.clock = clock if clock is not None else MissionClock(time_scale)
        self._launched_at: dict[int, float] = {}
        self._table: tuple[object, dict[int, set[int]]] = (None, {})
        self._off_pad: dict[int, _OffPad] = {}  #: drone -> the own path its launch flies

    def flies(self, path: LaunchPath, now: float) -> None:
        """The drone's launch starting now flies ``path`` (from its pad: its access legs). A
        restarted OCU says it again of each last launch off a pad: it may still be under way."""
        if path.from_pad:
            self._off_pad.pop(path.drone, None)
        else:
            legs = path_segments(self.planbook.mission.plan, path.drone, np.array(path.start))
            self._off_pad[path.drone] = _OffPad(path, legs, since=now)

    def flies_from_pad(self, drone: int) -> None:
        self._off_pad.pop(drone, None)

    def _on_own_path(self, drone: int, starting: set[int], now: float) -> _OffPad | None:
        """The off-pad path ``drone`` is flying now (None: none). It is on it from its launch
        until it has flown the path's time after it was heard at L (level to i^1), or until it
        is on the ground; a drone taken off its launch in the air (a pilot, a failsafe, return
        or land now) stays on it until it is down."""
        op = self._off_pad.get(drone)
        if op is None:
            return None
        if drone in starting:
            return op
        state = self.drones.state(drone)
        if state is None:  # not heard since a restart of the OCU: it may be on its way
            return op if now - op.since < self.clock.wall_s(op.path.seconds) + UNHEARD_S else None
        if state.on_ground:
            del self._off_pad[drone]  # down (or the launch failed): its path is free
            return None
        if state is AgentState.FLYING:
            op.up_at = now if op.up_at is None else op.up_at
            if now - op.up_at >= self.clock.wall_s(op.path.seconds) + MARGIN_S:
                del self._off_pad[drone]  # at i^1, on its cycle: its path is free
                return None
        return op

    def watch(self, starting: set[int], now: float) -> None:
        """(every tick) Note when each own-path launch is first heard at L; forget those flown."""
        for o in list(self._off_pad):
            self._on_own_path(o, starting, now)

    def crossing(self, path: LaunchPath, starting: set[int], now: float) -> int | None:
        """Another drone flying its own launch path too close to ``path`` (None: none)."""
        if path.from_pad:
            return None
        mine = path_segments(self.planbook.mission.plan, path.drone, np.array(path.start))
        for o in list(self._off_pad):
            other = None if o == path.drone else self._on_own_path(o, starting, now)
            if other is not None and between_paths_m(mine, other.segments) < path.requirement_m:
                return o
        return None

    def launched(self, drone: int, at: float) -> None:
        """Its launch was sent at ``at`` (wall seconds): on its launch legs from now."""
        self._launched_at[drone] = at

    def conflicts(self) -> dict[int, set[int]]:
        """Drone -> drones whose launch/landing legs conflict with its own (this plan)."""
        mission = self.planbook.mission
        if self._table[0] is not mission:
            table: dict[int, set[int]] = {}
            for a, b in mission.clearance.access_conflicts():
                table.setdefault(a, set()).add(b)
                table.setdefault(b, set()).add(a)
            self._table = (mission, table)
        return self._table[1]

    def busy(self, drone: int, starting: set[int], now: float) -> bool:
        """Is a drone that conflicts with ``drone`` on its access legs, or ``starting`` now?"""
        others = self.conflicts().get(drone, set())
        if not others:
            return False
        access = {x.drone: x.access_s for x in self.planbook.mission.schedule.slots}
        return any(
            o in starting
            or self.drones.state(o) in ON_ACCESS
            or now - self._launched_at.get(o, -1e18)
            < self.clock.wall_s(access.get(o, 0.0)) + MARGIN_S
            for o in others
        )
