"""The binding registry: which airframe (MAVLink system id) flies which drone (global index).

Every drone of the plan is bound to exactly one airframe and no airframe to two drones. A
drone starts on the airframe the service settings name (``[service.airframes]``), else system
id ``drone + 1``; a replacement (Algorithm 1, step 7) rebinds it, and that is persisted, so a
restarted OCU flies the same airframes. A new plan forgets every replacement. Looked up both
ways in O(1): the inverse is kept, not rebuilt per lookup.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping

from ocu.bus import Bus, PlanChanged, Rebound
from ocu.errors import Conflict
from ocu.store import Database


class Bindings:
    """drone <-> sysid, for the current plan."""

    def __init__(
        self, db: Database, *, drones: int, configured: Mapping[int, int], bus: Bus | None = None
    ) -> None:
        self._db = db
        self._bus = bus if bus is not None else Bus()  #: hears each Rebound
        self._configured = dict(configured)
        self._lock = threading.Lock()
        self._sysid: dict[int, int] = {}
        self._drone: dict[int, int] = {}
        self.reset(drones, forget=False)

    def first(self, drones: int) -> dict[int, int]:
        """The bindings a new plan of ``drones`` starts with: configured, else ``drone + 1``."""
        return {g: self._configured.get(g, g + 1) for g in range(drones)}

    def reset(self, drones: int, *, forget: bool = True) -> None:
        """Bind the drones of a (new) plan: stored replacements (unless ``forget``: a new plan
        drops them), else the configured airframe, else sysid ``drone + 1``."""
        if forget:
            self._db.clear_bindings()
        stored = {b.drone: b.sysid for b in self._db.bindings()}
        table = {g: stored.get(g, self._configured.get(g, g + 1)) for g in range(drones)}
        with self._lock:
            self._sysid = table
            self._drone = {s: d for d, s in table.items()}

    def on_plan(self, event: PlanChanged) -> None:
        if event.cause == "new":
            self.reset(event.mission.plan.drones)

    def sysid_of(self, drone: int) -> int:
        """The airframe flying ``drone`` (KeyError for a drone not in the plan)."""
        return self._sysid[drone]

    def drone_of(self, sysid: int) -> int | None:
        """The drone airframe ``sysid`` flies; None for a spare or a stranger."""
        return self._drone.get(sysid)

    def drones(self) -> list[int]:
        return list(self._sysid)

    def items(self) -> list[tuple[int, int]]:
        """(drone, sysid) pairs, by drone."""
        return list(self._sysid.items())

    def as_dict(self) -> dict[int, int]:
        return dict(self._sysid)

    def __contains__(self, drone: object) -> bool:
        return drone in self._sysid

    def who(self, sysid: int) -> str:
        """``drone 3 (airframe 4)``, or ``airframe 9`` for one that flies no drone."""
        drone = self._drone.get(sysid)
        return f"drone {drone} (airframe {sysid})" if drone is not None else f"airframe {sysid}"

    def bind(self, drone: int, sysid: int) -> int | None:
        """Airframe ``sysid`` now flies ``drone`` (persisted); returns the airframe it had.
        Refused (Conflict) if ``sysid`` already flies another drone."""
        with self._lock:
            if drone not in self._sysid:
                raise Conflict(f"drone {drone} is not in the plan")
            other = self._drone.get(sysid)
            if other is not None and other != drone:
                raise Conflict(f"airframe {sysid} already flies drone {other}")
            old = self._sysid[drone]
            self._db.bind(drone, sysid)
            self._drone.pop(old, None)
            self._sysid[drone] = sysid
            self._drone[sysid] = drone
        self._bus.publish(Rebound(drone, sysid, old))
        return old
