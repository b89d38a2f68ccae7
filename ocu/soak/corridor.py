"""Cross-track error flown against the leg each agent said it was flying, from ground truth.

Each agent's flight log (JSON lines, wall-clock ``t``) records every leg it starts as
``{"event": "leg", "from_seq", "to_seq", "rule"}``; between two leg records the drone flies the
first one. The planned path of a leg is :class:`ocu.safety.route.Routes`' (straight circulation
legs; access legs up or down above the pad), so a true position's distance from it is the
cross-track error the certificate's corridor must cover. Samples a drone flies without a
planned path (before its first leg, or an emergency return from mid-leg) are counted apart, as
are legs begun far from their planned path: a spare replacing a lost drone takes off where it
stands, not at the lost drone's pad, so its launch leg is a path no certificate covered.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ocu.planning.geodesy import FloatArray
from ocu.safety.route import Routes
from ocu.soak.truth import Truth

#: a leg whose first sample is this far from its planned path was begun somewhere else
START_OFF_M = 15.0
#: the share of tracked time a soak may spend outside the corridor
MAX_OUTSIDE = 0.001
#: the excursion a GPS error of sigma metres excuses: 3 sigma
GPS_SIGMAS = 3.0


@dataclass(frozen=True, slots=True)
class LegRecord:
    wall: float
    from_seq: int
    to_seq: int
    rule: int | None
    crc: int | None = None  #: the CRC of the table its seqs are in (None: not said)


#: agent states that end a flight's last leg (landed) or begin a new flight (a launch)
FLIGHT_ENDS = frozenset({"landed", "aborted", "waiting_gps", "idle"})


def read_legs(path: Path) -> list[LegRecord]:
    """The legs in an agent's flight log, in order; unreadable lines are skipped."""
    out: list[LegRecord] = []
    if not path.exists():
        return out
    crc: int | None = None  # the table in force (an airframe flown for two cells has two)
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line torn by a kill
        if not isinstance(rec, dict):
            continue
        event = rec.get("event")
        if (event == "table" and not rec.get("pending")) or event == "table_adopted":
            crc = int(rec.get("crc") or 0) or None
        if rec.get("event") == "state" and rec.get("state") in FLIGHT_ENDS:
            # a flight ends (or the next begins): no leg is flown until the next leg record,
            # so an airframe flown again (a swap, a replacement) is not judged on its last leg
            out.append(LegRecord(float(rec["t"]), -1, -1, None))
        elif rec.get("event") == "leg":
            rule = rec.get("rule")
            out.append(
                LegRecord(
                    float(rec["t"]),
                    int(rec["from_seq"]),
                    int(rec["to_seq"]),
                    int(rule) if isinstance(rule, int) else None,
                    crc,
                )
            )
    return out


def polyline_distance(p: FloatArray, points: tuple[tuple[float, float, float], ...]) -> FloatArray:
    """Distance of each row of ``p`` (m, 3) from the polyline through ``points``."""
    best = np.full(p.shape[0], np.inf)
    for a, b in itertools.pairwise(points):
        a_, ab = np.asarray(a), np.asarray(b) - np.asarray(a)
        ll = float(ab @ ab)
        u = np.zeros(p.shape[0]) if ll == 0.0 else np.clip((p - a_) @ ab / ll, 0.0, 1.0)
        d = np.linalg.norm(p - a_ - u[:, None] * ab, axis=1)
        best = np.minimum(best, d)
    return best


@dataclass
class Corridor:
    """Cross-track figures per airframe (sysid) and in total."""

    corridor_m: float
    max_m: dict[int, float] = field(default_factory=dict)
    outside_s: dict[int, float] = field(default_factory=dict)
    tracked_s: dict[int, float] = field(default_factory=dict)
    unplanned_s: dict[int, float] = field(default_factory=dict)
    off_start_s: dict[int, float] = field(default_factory=dict)
    p99_m: float = 0.0
    p999_m: float = 0.0
    #: per airframe: the excursion beyond the corridor its GPS error excuses (3 sigma)
    gps_allowance_m: dict[int, float] = field(default_factory=dict)

    @property
    def fraction_outside(self) -> float:
        tracked = sum(self.tracked_s.values())
        return sum(self.outside_s.values()) / tracked if tracked else 0.0

    def excursions(self) -> dict[int, float]:
        """Per airframe: how far beyond corridor + GPS allowance it flew (only those that did)."""
        out = {}
        for s, worst in self.max_m.items():
            beyond = worst - self.corridor_m - self.gps_allowance_m.get(s, 0.0)
            if beyond > 0.0:
                out[s] = round(beyond, 3)
        return out

    def inside(self) -> bool:
        """The soak's corridor criterion: at most MAX_OUTSIDE of the tracked time outside the
        corridor, and no excursion beyond it by more than the GPS error the airframe had."""
        return self.fraction_outside <= MAX_OUTSIDE and not self.excursions()

    def as_dict(self) -> dict[str, object]:
        tracked = sum(self.tracked_s.values())
        outside = sum(self.outside_s.values())
        return {
            "corridor_m": self.corridor_m,
            "max_cross_track_m": round(max(self.max_m.values(), default=0.0), 3),
            "p99_cross_track_m": round(self.p99_m, 3),
            "p999_cross_track_m": round(self.p999_m, 3),
            "beyond_corridor_and_gps_m": {str(s): v for s, v in self.excursions().items()},
            "seconds_outside_corridor": round(outside, 2),
            "fraction_outside_corridor": round(self.fraction_outside, 6),
            "max_fraction_outside": MAX_OUTSIDE,
            "seconds_tracked": round(tracked, 1),
            "seconds_without_planned_path": round(sum(self.unplanned_s.values()), 1),
            "seconds_on_legs_begun_off_their_path": {
                str(s): round(v, 1) for s, v in sorted(self.off_start_s.items())
            },
            "per_sysid": {
                str(s): {
                    "max_m": round(self.max_m[s], 3),
                    "outside_s": round(self.outside_s[s], 2),
                    "tracked_s": round(self.tracked_s[s], 1),
                }
                for s in sorted(self.max_m)
            },
        }


def cross_track(
    truth: Truth,
    routes: Routes | Mapping[int, Routes],
    legs: dict[int, list[LegRecord]],
    corridor_m: float,
    gps_sigma_m: dict[int, float] | None = None,
    by_table: Mapping[int, Routes] | None = None,
) -> Corridor:
    """Cross-track error of every airborne sample against the leg its agent was flying;
    ``routes``: the table's (one cell), or per airframe its cell's (many cells: the seqs an
    agent reports are in its own cell's table); ``by_table``: per table CRC, its cell's routes,
    which judge each leg whose record says its table (a spare that served two cells is judged
    on each cell's table in turn); ``gps_sigma_m``: per airframe, the GPS error (1-sigma) it
    flew with."""
    out = Corridor(corridor_m=corridor_m)
    for s, sigma in (gps_sigma_m or {}).items():
        out.gps_allowance_m[s] = GPS_SIGMAS * sigma
    dt = np.diff(truth.sim, append=truth.sim[-1])
    errors: list[FloatArray] = []
    for sysid in truth.sysids:
        flown = routes if isinstance(routes, Routes) else routes.get(sysid)
        tables = by_table or {}
        record = legs.get(sysid, [])
        if flown is None and not any(r.crc in tables for r in record):
            continue  # an airframe that flew no drone's table
        a = truth.column(sysid)
        up = truth.airborne[:, a] & truth.alive[:, a]  # a killed airframe falls: not flown
        starts = truth.sim_at_wall(np.array([r.wall for r in record])) if record else np.zeros(0)
        # index of the leg flown at each sample (-1: before the first leg)
        which = np.searchsorted(starts, truth.sim, side="right") - 1
        err = np.full(truth.samples, np.nan)
        for li in np.unique(which[up]):
            sel = up & (which == li)
            leg = record[li] if li >= 0 else None
            table = None if leg is None else tables.get(leg.crc or 0, flown)
            route = (
                None
                if leg is None or leg.from_seq < 0 or table is None
                else table.route(leg.from_seq, leg.to_seq, leg.rule)
            )
            if route is None:
                continue
            e = polyline_distance(truth.pos[sel, a], route.points)
            if e[0] > START_OFF_M:  # begun far from its planned path: a spare launched away
                out.off_start_s[sysid] = out.off_start_s.get(sysid, 0.0) + float(dt[sel].sum())
                continue  # from its pad flies an unplanned path (counted apart, not as error)
            err[sel] = e
        planned = up & ~np.isnan(err)
        out.unplanned_s[sysid] = float(dt[up & np.isnan(err)].sum()) - out.off_start_s.get(
            sysid, 0.0
        )
        out.tracked_s[sysid] = float(dt[planned].sum())
        out.max_m[sysid] = float(np.nanmax(err)) if planned.any() else 0.0
        out.outside_s[sysid] = float(dt[planned & (err > corridor_m)].sum())
        errors.append(err[planned])
    every = np.concatenate(errors) if errors else np.zeros(0)
    out.p99_m = float(np.percentile(every, 99)) if every.size else 0.0
    out.p999_m = float(np.percentile(every, 99.9)) if every.size else 0.0
    return out
