"""Where a launch starts: the one place that judges an airframe's launch from where it stands.

From its pad a drone flies the certified access legs. From anywhere else (a spare carried out,
or a drone that landed where land-now, a failsafe or a forged command put it) its path up to L
and over to its first waypoint must clear every other drone's legs by the plan's requirement,
or it is not launched. Persistent flying goes further: it relaunches only from the pad.
"""

from __future__ import annotations

import numpy as np

from ocu.errors import Conflict
from ocu.fleet.fleet import Fleet
from ocu.safety.launch_path import LaunchPath, launch_path, pad_tolerance_m
from ocu.service.planbook import PlanBook


class LaunchSite:
    """Positions of airframes against their drones' pads, in the current plan."""

    def __init__(self, *, fleet: Fleet, planbook: PlanBook) -> None:
        self.fleet, self.planbook = fleet, planbook

    def position(self, sysid: int) -> tuple[float, float, float] | None:
        """ENU of airframe ``sysid`` now, if it is heard with a 3-D fix (else None)."""
        af = self.fleet.get(sysid)
        if af is None or af.lost or af.lat is None or af.lon is None or af.gps_fix < 3:
            return None
        e, n, u = self.planbook.mission.plan.frame.to_enu(
            af.lat, af.lon, max(0.0, af.alt_rel_m or 0.0)
        )
        return float(e), float(n), float(u)

    def pad_text(self, drone: int) -> str:
        """Where drone ``drone``'s pad is, for the operator who must carry an airframe there."""
        plan = self.planbook.mission.plan
        lat, lon, _ = (float(x) for x in plan.pads_geodetic()[drone])
        return f"lat {lat:.7f}, lon {lon:.7f}, within {pad_tolerance_m(plan):g} m"

    def path(self, drone: int, sysid: int) -> LaunchPath | None:
        """The path airframe ``sysid`` would fly as drone ``drone`` (None: no position yet)."""
        start = self.position(sysid)
        if start is None:
            return None
        return launch_path(self.planbook.mission.plan, drone, np.array(start))

    def check(self, drone: int, sysid: int, *, spare: bool = False) -> LaunchPath:
        """The launch path, or a Conflict saying why there is none that is certified."""
        who = f"airframe {sysid}" if spare else f"drone {drone} (airframe {sysid})"
        path = self.path(drone, sysid)
        if path is None:
            raise Conflict(
                f"{who} has reported no position with a 3-D GPS fix yet: its launch path "
                "cannot be checked (wait for its GPS fix)"
            )
        if not path.ok:
            verb = f"cannot replace drone {drone}" if spare else "is not launched"
            raise Conflict(
                f"{who} {verb} from where it stands: its {path.describe()}. Carry it to drone "
                f"{drone}'s pad ({self.pad_text(drone)}) and ask again"
            )
        return path

    def away_from_pad_m(self, drone: int, sysid: int) -> float | None:
        """How far airframe ``sysid`` stands from drone ``drone``'s pad, horizontally: 0 within
        the pad tolerance (on the pad), None when its position is not known."""
        path = self.path(drone, sysid)
        if path is None:
            return None
        if path.from_pad:
            return 0.0
        pad = self.planbook.mission.plan.pads[drone]
        return float(np.hypot(path.start[0] - pad[0], path.start[1] - pad[1]))

    def on_pad(self, drone: int, sysid: int) -> bool | None:
        """Does airframe ``sysid`` stand on drone ``drone``'s pad (None: position not known)?
        (The cheap half of :meth:`path`: no clearance is measured.)"""
        start = self.position(sysid)
        if start is None:
            return None
        plan = self.planbook.mission.plan
        pad = plan.pads[drone]
        return float(np.hypot(start[0] - pad[0], start[1] - pad[1])) <= pad_tolerance_m(plan)

    def pad_under(self, sysid: int) -> int | None:
        """The drone whose pad airframe ``sysid`` stands on (None: on none, or not known)."""
        start = self.position(sysid)
        if start is None:
            return None
        plan = self.planbook.mission.plan
        d = np.hypot(plan.pads[:, 0] - start[0], plan.pads[:, 1] - start[1])
        g = int(np.argmin(d))
        return g if float(d[g]) <= pad_tolerance_m(plan) else None
