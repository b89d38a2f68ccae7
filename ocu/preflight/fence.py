"""Each drone's fence on its autopilot, uploaded and read back before every launch.

The fence is the drone's inclusion polygon (:mod:`ocu.safety.fence`): ``margin`` (the plan's
requirement) outside its cell's legs and pads. Its ceiling and what a breach does are the
preflight profile's parameters (``FENCE_ENABLE`` 1, ``FENCE_TYPE`` 5: altitude and polygon,
``FENCE_ALT_MAX``, ``FENCE_ACTION`` land or brake). The polygon goes to the autopilot
(component 1) through the mission protocol as MAV_MISSION_TYPE_FENCE items
(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, the vertex count in param1) and is read back item
by item: a fence that does not read back exactly fails the launch, saying which point.

It is uploaded at each launch, after the airframe's preflight verdict and before its table:
the airframe that flies a drone can change (a spare takes over its swarm ID), and another ground
station may have changed the fence since. ArduCopter refuses to arm outside its fence and
refuses GUIDED destinations outside it, so a fence that does not hold the drone's pad and legs
would stop the launch on the autopilot; this one holds them by ``inner_m``, measured.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import PlanChanged
from ocu.link.hub import LinkHub
from ocu.link.mission import FENCE, Item, push_and_verify
from ocu.planning.plan import Plan
from ocu.preflight.params import AUTOPILOT
from ocu.safety.fence import Fence, FloatArr, fence_for
from ocu.store import Database

VERTEX = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
UPLOADED_META = "fences_uploaded"  #: database meta key: what each airframe was given


def fence_items(fence: Fence) -> list[Item]:
    """The fence as mission items, in the form ArduCopter reads them back (frame 0, no
    altitude, the vertex count in param1)."""
    n = len(fence.latlon)
    return [
        Item(seq=i, lat=float(lat), lon=float(lon), alt=0.0, command=VERTEX,
             frame=mavlink.MAV_FRAME_GLOBAL, param1=float(n))
        for i, (lat, lon) in enumerate(fence.latlon)
    ]  # fmt: skip


class Fences:
    """The plan's fences (built once per plan, on demand) and what each airframe holds."""

    def __init__(
        self, *, hub: LinkHub, plan: Plan, clock: Callable[[], float] = time.time,
        db: Database | None = None,
    ) -> None:  # fmt: skip
        self.hub, self.clock, self.db = hub, clock, db
        self._plan = plan
        self._fences: dict[int, Fence] = {}
        self._lock = threading.Lock()
        #: airframe -> the fence it was last given and read back (kept in the database: the
        #: autopilot keeps it across a restart of the OCU, so the OCU must know it too)
        kept = json.loads(db.get_meta(UPLOADED_META) or "{}") if db is not None else {}
        self.uploaded: dict[int, dict[str, Any]] = {int(k): v for k, v in kept.items()}

    def on_plan(self, event: PlanChanged) -> None:
        with self._lock:
            self._plan, self._fences = event.mission.plan, {}

    def fence(self, drone: int) -> Fence:
        with self._lock:
            plan = self._plan
            f = self._fences.get(drone)
        if f is None:
            f = fence_for(plan, drone)
            with self._lock:
                if self._plan is plan:
                    self._fences[drone] = f
        return f

    def upload(self, sysid: int, drone: int, *, start: FloatArr | None = None) -> Fence:
        """Give airframe ``sysid`` drone ``drone``'s fence and read it back (raises
        MissionPushError saying which point failed). ``start``: where the airframe stands when
        it launches off its pad (ENU), which the fence must hold too."""
        if start is None:
            f = self.fence(drone)
        else:
            with self._lock:
                plan = self._plan
            f = fence_for(plan, drone, start=start)
        seconds = push_and_verify(self.hub, sysid, AUTOPILOT, fence_items(f), mission_type=FENCE)
        with self._lock:
            self.uploaded[sysid] = {
                "drone": drone, "at": self.clock(), "points": len(f.latlon),
                "seconds": round(seconds, 3), "off_pad": start is not None,
            }  # fmt: skip
            if self.db is not None:  # (under the lock: two uploads save in their order)
                kept = json.dumps({str(k): v for k, v in self.uploaded.items()})
                self.db.set_meta(UPLOADED_META, kept)
        return f

    def json(self, drones: list[int] | None = None) -> dict[str, Any]:
        """The fences of ``drones`` (default: every drone of the plan) and every upload."""
        with self._lock:
            plan = self._plan
            uploaded = {str(s): dict(u) for s, u in sorted(self.uploaded.items())}
        chosen = range(plan.drones) if drones is None else drones
        fences = [self.fence(d).json(plan) for d in chosen]
        return {
            "margin_m": plan.requirement_m,
            "least_inner_m": min((f["inner_m"] for f in fences), default=None),
            "least_breach_m": min((f["breach_m"] for f in fences), default=None),
            "drones": fences, "airframes": uploaded,
        }  # fmt: skip
