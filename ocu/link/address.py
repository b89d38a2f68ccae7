"""Airframe ids: which airframe a message is from, when links carry separate system ids.

A MAVLink system id is 8 bits, so one radio network holds at most 254 vehicles. A swarm of
1000 flies on several links, each with its own system ids 1..254. Above the
:class:`~ocu.link.hub.LinkHub` every airframe has one *airframe id*: its system id plus the
``id_offset`` of the link it is heard on (skybrush-server names networks' UAVs the same way).
A link is given as its connection string with an optional offset::

    udpin:127.0.0.1:14551?id_offset=1000      # system 17 on it is airframe 1017
    udpin:127.0.0.1:14552?budget=7200         # a radio of 7 200 B/s (ocu/link/budget.py)
    udpin:127.0.0.1:14553?id_offset=1000&budget=7200

Links without an offset share the system ids 1..255 (redundant radios to the same vehicles: a
system is reached on the link it was last heard on). Two links with different offsets must
not give overlapping airframe ids. The hub alone translates: it hands listeners and waiters the
airframe id of each message, and a message sent to an airframe id goes out on that airframe's
link with ``target_system`` set back to its system id.
"""

from __future__ import annotations

import itertools
import math

from ocu.errors import ConfigError

SYSTEM_IDS = 255  #: system ids 1..255 on one link
MAX_ID_OFFSET = 1_000_000


LINK_OPTIONS = "?id_offset=N and budget=B (B/s), joined with '&'"


def link_options(spec: str) -> tuple[str, int, float | None]:
    """``(connection string, id offset, budget in bytes/s or None)`` of ``URL`` or
    ``URL?id_offset=N&budget=B``. ``budget``: what the link's radio carries per second of
    autopilot time, both directions together (the OCU fits its telemetry requests to it)."""
    url, sep, query = spec.partition("?")
    if not sep:
        return spec, 0, None
    offset, budget = 0, None
    for part in query.split("&"):
        key, eq, value = part.partition("=")
        if key not in ("id_offset", "budget") or not eq:
            raise ConfigError(f"{spec!r}: the link options are {LINK_OPTIONS}, got {part!r}")
        if key == "id_offset":
            try:
                offset = int(value)
            except ValueError:
                raise ConfigError(
                    f"{spec!r}: id_offset must be a whole number, not {value!r}"
                ) from None
            if not 0 <= offset <= MAX_ID_OFFSET:
                raise ConfigError(f"{spec!r}: id_offset must be within 0..{MAX_ID_OFFSET}")
        else:
            try:
                budget = float(value)
            except ValueError:
                budget = math.nan
            if not (math.isfinite(budget) and budget >= 100.0):
                raise ConfigError(
                    f"{spec!r}: budget is the link's bytes per second (a number >= 100, e.g. "
                    f"7200 for a 57.6 kbit/s radio), not {value!r}"
                )
    return url, offset, budget


def parse_link(spec: str) -> tuple[str, int]:
    """``(connection string, id offset)`` of ``URL`` or ``URL?id_offset=N[&budget=B]``."""
    url, offset, _ = link_options(spec)
    return url, offset


def offsets(specs: list[str]) -> list[int]:
    """The links' distinct id offsets, smallest first."""
    return sorted({parse_link(s)[1] for s in specs})


def check_offsets(specs: list[str]) -> None:
    """Links with different offsets must give disjoint airframe ids (offset + 1..255)."""
    for a, b in itertools.pairwise(offsets(specs)):
        if b - a < SYSTEM_IDS:
            raise ConfigError(
                f"MAVLink links with id_offset {a} and {b} would give the same airframe ids "
                f"(each link has system ids 1..{SYSTEM_IDS}): space the offsets at least "
                f"{SYSTEM_IDS} apart, e.g. 0, 1000, 2000"
            )


def unreachable(airframes: dict[int, int], specs: list[str]) -> str | None:
    """Why some drones' airframe ids are on no link (``drone -> airframe id``), or None."""
    spans = offsets(specs)
    bad = {d: a for d, a in airframes.items() if not any(0 < a - o <= SYSTEM_IDS for o in spans)}
    if not bad:
        return None
    shown = ", ".join(f"drone {d} -> {a}" for d, a in list(bad.items())[:5])
    more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
    ranges = ", ".join(f"{o + 1}..{o + SYSTEM_IDS}" for o in spans)
    return (
        f"{len(bad)} drones are bound to airframe ids no MAVLink link carries ({shown}{more}; "
        f"the links carry {ranges}): bind them in [service.airframes] or add a link with "
        "?id_offset=N (a swarm past 254 drones needs several links)"
    )
