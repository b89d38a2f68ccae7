"""The vehicle's fence, as ArduCopter 4.5.5 keeps it (AC_Fence, AC_PolyFence_loader).

Read from ArduCopter 4.5.5 SITL:

- a fence plan (MAV_MISSION_TYPE_FENCE) is checked whole when its upload ends: a polygon of
  fewer than 3 vertices fails with MAV_MISSION_ERROR and "Fence validation failed", and the old
  fence stays; an accepted one says "Fence Indexed OK" (debug severity);
- ``FENCE_ENABLE`` 1 turns it on, ``FENCE_TYPE`` says what is checked (bit 0 the altitude
  ceiling ``FENCE_ALT_MAX`` above home, bit 1 the circle ``FENCE_RADIUS`` around home, bit 2 the
  polygons: outside any inclusion polygon or inside any exclusion polygon is a breach);
- arming outside the fence is refused ("vehicle outside fence"); a GUIDED destination outside
  it is refused;
- a new breach while armed says "Fence Breached" and, unless ``FENCE_ACTION`` is 0 (report
  only), disarms a vehicle on the ground and otherwise changes mode: 1 RTL (LAND if RTL is
  refused), 2 LAND, 3 SmartRTL (here RTL) or RTL or LAND, 4 BRAKE or LAND, 5 SmartRTL (here
  LAND) or LAND. A drone that landed outside stays outside: it cannot arm again there.

Checked on the estimated position, like the autopilot (at ``CHECK_HZ`` of simulated time).
Not simulated: ArduCopter's avoidance, which slows a velocity target to stop about
``FENCE_MARGIN`` short of the fence (in ArduCopter a runaway in GUIDED stops just inside).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._flight import Mode
from sitl._geo import ne_from_latlon

if TYPE_CHECKING:
    from sitl._mission_items import MissionItem
    from sitl._vehicle import Vehicle

M = mavlink
ALT_MAX, CIRCLE, POLYGON = 1, 2, 4
CHECK_HZ = 10.0
POLY_INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


STORAGE_BYTES = 560  #: fitted: one polygon of 69 points fits ArduCopter SITL's, of 70 not


def _stored_bytes(items: list[MissionItem]) -> int:
    """The size of a fence in AC_PolyFence_loader's storage (a header, each polygon's type and
    count then 8 bytes a point, a circle 13, a return point 9, an end marker)."""
    size, i = 5, 0
    while i < len(items):
        it = items[i]
        if it.command in (POLY_INCLUSION, POLY_EXCLUSION):
            count = max(int(it.param1), 1)
            size += 2 + 8 * count
            i += count
            continue
        size += 13 if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION) else 9
        i += 1
    return size


def validate(items: list[MissionItem]) -> list[str]:
    """ArduCopter's check of a whole fence plan: what it says is wrong (nothing: accepted)."""
    if _stored_bytes(items) > STORAGE_BYTES:
        return ["Fence exceeds storage size"]
    wrong = _shape_error(items)
    return [] if wrong is None else [wrong, "Fence validation failed"]


def _shape_error(items: list[MissionItem]) -> str | None:
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (POLY_INCLUSION, POLY_EXCLUSION):
            count = int(it.param1)
            if count < 3:
                return f"Invalid vertex count ({count})"
            run = items[i : i + count]
            if len(run) < count or any(
                r.command != it.command or int(r.param1) != count for r in run
            ):
                return "Incomplete polygon"
            i += count
            continue
        if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION) and it.param1 <= 0:
            return "Invalid radius"
        i += 1
    return None


def _inside(ring: list[tuple[float, float]], n: float, e: float) -> bool:
    """Even-odd rule (as AC_PolyFence_loader's Polygon_outside)."""
    inside = False
    j = len(ring) - 1
    for k, (nk, ek) in enumerate(ring):
        nj, ej = ring[j]
        if (ek > e) != (ej > e) and n < (nj - nk) * (e - ek) / (ej - ek) + nk:
            inside = not inside
        j = k
    return inside


@dataclass(slots=True)
class _Polygon:
    ring: list[tuple[float, float]]  #: (north, east) metres in the fleet's local frame
    inclusion: bool
    centre: tuple[float, float]
    inner: float  #: a disc this wide around ``centre`` is inside (a quick accept); 0: none

    @classmethod
    def of(cls, ring: list[tuple[float, float]], inclusion: bool) -> _Polygon:
        cn = sum(p[0] for p in ring) / len(ring)
        ce = sum(p[1] for p in ring) / len(ring)
        inner = 0.0
        if _inside(ring, cn, ce):
            inner = min(_edge_distance(ring[k - 1], ring[k], cn, ce) for k in range(len(ring)))
        return cls(ring, inclusion, (cn, ce), inner)

    def contains(self, n: float, e: float) -> bool:
        if self.inner > 0 and math.hypot(n - self.centre[0], e - self.centre[1]) < self.inner:
            return True
        return _inside(self.ring, n, e)


def _edge_distance(a: tuple[float, float], b: tuple[float, float], n: float, e: float) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    ll = dn * dn + de * de
    t = 0.0 if ll == 0 else max(0.0, min(1.0, ((n - a[0]) * dn + (e - a[1]) * de) / ll))
    return math.hypot(n - a[0] - t * dn, e - a[1] - t * de)


class Fence:
    """The fence of one vehicle: what it holds, whether a position breaches it, the action."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.polygons: list[_Polygon] = []
        self.circles: list[tuple[float, float, float, bool]] = []  #: north, east, radius, incl
        self.breaches = 0  #: bits of the fence types breached now
        self.breach_count = 0
        self._next_check = 0.0

    def load(self, items: list[MissionItem]) -> None:
        """Index an accepted fence plan in the vehicle's local frame."""
        f, i = self.v.fleet, self.v.i
        lat0, lon0 = float(f.lat0[i]), float(f.lon0[i])

        def ne(it: MissionItem) -> tuple[float, float]:
            n, e = ne_from_latlon(lat0, lon0, it.x * 1e-7, it.y * 1e-7)
            return float(n), float(e)

        polygons, circles = [], []
        k = 0
        while k < len(items):
            it = items[k]
            if it.command in (POLY_INCLUSION, POLY_EXCLUSION):
                count = int(it.param1)
                ring = [ne(r) for r in items[k : k + count]]
                polygons.append(_Polygon.of(ring, it.command == POLY_INCLUSION))
                k += count
                continue
            if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
                n, e = ne(it)
                circles.append((n, e, float(it.param1), it.command == CIRCLE_INCLUSION))
            k += 1
        self.polygons, self.circles = polygons, circles

    @property
    def enabled(self) -> bool:
        return self.v.params["FENCE_ENABLE"] == 1

    def _types(self) -> int:
        return int(self.v.params["FENCE_TYPE"])

    def outside(self, n: float, e: float, rel_alt: float) -> int:
        """The fence types the local position (north, east; altitude above home) breaches."""
        types, p, out = self._types(), self.v.params, 0
        if types & ALT_MAX and rel_alt > p["FENCE_ALT_MAX"]:
            out |= ALT_MAX
        fl = self.v.flight
        if types & CIRCLE and fl.home is not None:
            hn, he, _ = fl.local_of(*fl.home)
            if math.hypot(n - hn, e - he) > p["FENCE_RADIUS"]:
                out |= CIRCLE
        if types & POLYGON and self._outside_polygons(n, e):
            out |= POLYGON
        return out

    def _outside_polygons(self, n: float, e: float) -> bool:
        for poly in self.polygons:
            if poly.contains(n, e) != poly.inclusion:
                return True
        for cn, ce, r, inclusion in self.circles:
            if (math.hypot(n - cn, e - ce) <= r) != inclusion:
                return True
        return False

    def _here(self) -> tuple[float, float, float]:
        fl = self.v.flight
        n, e, u = (float(x) for x in self.v.fleet.kin.estimate(self.v.i))
        return n, e, u + float(self.v.fleet.alt0[self.v.i]) - fl.home_alt()

    def prearm_failure(self) -> str | None:
        """ArduCopter's pre-arm check of the fence (None when it passes)."""
        if not self.enabled:
            return None
        if self.v.flight.home is None:
            return "Fence enabled, need position estimate"
        if self.outside(*self._here()) & (POLYGON | CIRCLE):
            return "vehicle outside fence"
        return None

    def allows(self, n: float, e: float) -> bool:
        """May GUIDED fly to this local position (ArduCopter refuses one outside the fence)?"""
        if not self.enabled or not self._types() & POLYGON:
            return True
        return not self._outside_polygons(n, e)

    def check(self, now: float) -> None:
        """The autopilot's fence check: act on a new breach (call every step; cheap)."""
        if now < self._next_check:
            return
        self._next_check = now + 1.0 / CHECK_HZ
        fl = self.v.flight
        if not self.enabled or not fl.armed:  # (disarmed it only matters to arming, which
            self.breaches = 0  # checks for itself)
            return
        now_out = self.outside(*self._here())
        new = now_out & ~self.breaches
        self.breaches = now_out
        if not new:
            return
        self.breach_count += 1
        self.v.statustext(M.MAV_SEVERITY_NOTICE, "Fence Breached")
        action = int(self.v.params["FENCE_ACTION"])
        if action == 0:
            return
        if not fl.airborne:
            fl.disarm(force=True, reason="fence breach")
            return
        first = {1: Mode.RTL, 2: Mode.LAND, 3: Mode.RTL, 4: Mode.BRAKE}.get(action, Mode.LAND)
        if not fl.set_mode(int(first)):
            fl.set_mode(int(Mode.LAND))
