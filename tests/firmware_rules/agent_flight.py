"""Reading a recorded flight: the autopilot's own telemetry (as the test OCU heard it) turned
into visited waypoints and position-target changes, to check the agents independently of
their own flight logs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from agent_ocu import Heard

from ocu.planning.waypoint_table import WaypointTable

EARTH_R = 6_371_008.8


@dataclass(frozen=True, slots=True)
class Sample:
    t: float
    lat: float
    lon: float
    alt: float  #: relative to home for positions, AMSL for targets


def dist(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    mean = math.radians((a[0] + b[0]) / 2)
    n = math.radians(b[0] - a[0]) * EARTH_R
    e = math.radians(b[1] - a[1]) * EARTH_R * math.cos(mean)
    return math.sqrt(n * n + e * e + (b[2] - a[2]) ** 2)


def positions(heard: Sequence[Heard]) -> list[Sample]:
    return [
        Sample(h.t, h.msg.lat * 1e-7, h.msg.lon * 1e-7, h.msg.relative_alt / 1000.0)
        for h in heard
        if h.msg.get_type() == "GLOBAL_POSITION_INT" and h.msg.get_srcComponent() == 1
        and h.msg.lat != 0
    ]  # fmt: skip


def waypoint_points(
    tables: Sequence[WaypointTable], drone: int
) -> dict[int, list[tuple[float, float, float]]]:
    """Where each table seq is flown (relative altitude), in every given table version; the
    pad seq is the point at L above the pad (where the way home ends)."""
    out: dict[int, list[tuple[float, float, float]]] = {}
    for table in tables:
        pad = table.items[table.pad_seq(drone)]
        low = table.items[table.low_seq(drone)].alt
        for it in table.items[1 : 1 + 2 * table.vertices]:
            out.setdefault(it.seq, []).append((it.lat, it.lon, it.alt - pad.alt))
        out.setdefault(table.pad_seq(drone), []).append((pad.lat, pad.lon, low - pad.alt))
    return out


def visits(
    samples: Sequence[Sample], points: dict[int, list[tuple[float, float, float]]], radius: float
) -> list[int]:
    """Table seqs the vehicle came within ``radius`` of, in order (repeats collapsed)."""
    out: list[int] = []
    for s in samples:
        here = (s.lat, s.lon, s.alt)
        for seq, pts in points.items():
            if any(dist(here, p) <= radius for p in pts):
                if not out or out[-1] != seq:
                    out.append(seq)
                break
    return out


def is_subsequence(part: Sequence[int], whole: Sequence[int]) -> bool:
    it = iter(whole)
    return all(x in it for x in part)
