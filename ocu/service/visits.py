"""Coverage from the agents' reports: each reached vertex waypoint
(:class:`~ocu.bus.WaypointReached`) is a visit of that vertex by the drone that reached it.
A new plan starts a new count; an edit keeps it (the vertices and the table layout stay)."""

from __future__ import annotations

import time
from collections.abc import Callable

from ocu.bus import PlanChanged, WaypointReached
from ocu.fleet.coverage import Coverage
from ocu.planning.plan import Plan
from ocu.planning.waypoint_table import WaypointTable, cell_tables
from ocu.service.bindings import Bindings
from ocu.store import Database


class Visits:
    def __init__(
        self, db: Database, plan: Plan, bindings: Bindings, *, time_scale: float,
        clock: Callable[[], float] = time.time, mission: Callable[[float], float] | None = None,
    ) -> None:  # fmt: skip
        self._db, self._bindings, self._time_scale, self._clock = db, bindings, time_scale, clock
        self._mission = mission  #: the vehicles' mission time of a wall instant (gaps so)
        self._start(plan)

    def _start(self, plan: Plan) -> None:
        self._plan = plan
        self.tables: tuple[WaypointTable, ...] = cell_tables(plan)  #: by cell: seq -> place
        keys = [(c.index, j) for c in plan.cells for j in range(c.n)]
        self.coverage = Coverage(
            self._db, keys, time_scale=self._time_scale, since=self._clock(), mission=self._mission
        )

    def on_plan(self, event: PlanChanged) -> None:
        if event.cause == "new":
            self._start(event.mission.plan)

    def on_reached(self, event: WaypointReached) -> None:
        drone = self._bindings.drone_of(event.airframe.sysid)
        if drone is None or not 0 <= drone < self._plan.drones:
            return  # a spare: it flies no table
        place = self.tables[self._plan.cell_of(drone)[0].index].where(event.seq)
        if place is None or place.vertex is None:
            return  # a spare, home, a pad, or a seq past the table
        assert place.cell is not None and place.level is not None
        self.coverage.visit(
            cell=place.cell, vertex=place.vertex, level=place.level, drone=drone, at=event.at
        )
