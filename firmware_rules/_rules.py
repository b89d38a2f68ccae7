"""The five flying rules of Section IV, as one pure function.

Every drone runs exactly this code; drones differ only by their swarm ID ``i``. Errata fixed
(see DESIGN.md): the paper writes "mod k" in rules 2-4 where it means mod n.

With a1 = 1 and a2 = k - 1, drone i flies the cycle
``i^1 -> (i+1)^2 -> (i+k)^1 -> (i+k+1)^2 -> ... -> i^1``: a1 legs climb L -> H, a2 legs descend
H -> L. Low waypoint j^1 belongs to drone j mod k, high waypoint j^2 to drone (j-1) mod k.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from firmware_rules._errors import RuleError
from firmware_rules._waypoint import Level, Waypoint, maintenance


class Rule(enum.IntEnum):
    """Which rule chose the next waypoint (the paper's numbering)."""

    LAUNCH = 1  #: at maintenance: climb to i^1
    CLIMB = 2  #: at a low waypoint j^1, j != i: take a1 to (j+1)^2
    ANOTHER_ROUND = 3  #: at i^1 with energy for another round: take a1 to (i+1)^2
    DESCEND = 4  #: at a high waypoint j^2: take a2 to (j+k-1)^1
    RETURN = 5  #: at i^1 without energy for another round: back to maintenance


@dataclass(frozen=True, slots=True)
class Step:
    """The decision of one rule: where to fly next and why."""

    to: Waypoint
    rule: Rule


def check_swarm(k: int, n: int) -> None:
    """Raise :class:`RuleError` unless (k, n) admits the method: k >= 3, n > k, k | n."""
    if k < 3:
        raise RuleError(f"k = {k}: the method needs at least 3 drones (k >= 3)")
    if n <= k:
        raise RuleError(f"n = {n} must exceed k = {k} (use n = q*k with q >= 2)")
    if n % k != 0:
        raise RuleError(f"k = {k} does not divide n = {n}; use a multiple of k such as {2 * k}")


def low_owner(vertex: int, *, k: int) -> int:
    """The drone that flies the low waypoint ``vertex^1``: vertex mod k."""
    return vertex % k


def high_owner(vertex: int, *, k: int) -> int:
    """The drone that flies the high waypoint ``vertex^2``: (vertex - 1) mod k."""
    return (vertex - 1) % k


def next_step(*, drone_id: int, at: Waypoint, k: int, n: int, another_round: bool) -> Step:
    """Rules 1-5: the next waypoint of drone ``drone_id`` standing at waypoint ``at``.

    ``another_round`` is the energy decision (rules 3 and 5); it only matters at ``i^1``.
    Raises :class:`RuleError` if ``at`` is not a waypoint this drone ever flies.
    """
    check_swarm(k, n)
    i = drone_id
    if not 0 <= i < k:
        raise RuleError(f"drone ID {i} is outside 0..{k - 1}")
    if at.level is Level.PAD:
        return Step(Waypoint(i, Level.LOW), Rule.LAUNCH)
    j = at.vertex
    if not 0 <= j < n:
        raise RuleError(f"vertex {j} is outside 0..{n - 1}")
    if at.level is Level.LOW:
        if low_owner(j, k=k) != i:
            raise RuleError(f"low waypoint {at} belongs to drone {low_owner(j, k=k)}, not {i}")
        if j != i:
            return Step(Waypoint((j + 1) % n, Level.HIGH), Rule.CLIMB)
        if another_round:
            return Step(Waypoint((j + 1) % n, Level.HIGH), Rule.ANOTHER_ROUND)
        return Step(maintenance(n), Rule.RETURN)
    if high_owner(j, k=k) != i:
        raise RuleError(f"high waypoint {at} belongs to drone {high_owner(j, k=k)}, not {i}")
    return Step(Waypoint((j + k - 1) % n, Level.LOW), Rule.DESCEND)


def next_waypoint(*, drone_id: int, at: Waypoint, k: int, n: int, another_round: bool) -> Waypoint:
    """Shorthand for ``next_step(...).to``."""
    return next_step(drone_id=drone_id, at=at, k=k, n=n, another_round=another_round).to


def cycle(*, drone_id: int, k: int, n: int) -> list[Waypoint]:
    """Drone ``drone_id``'s cycle, found by running the rules from ``i^1`` until it returns.

    The list starts at ``i^1`` and does not repeat it at the end: 2n/k waypoints alternating
    low/high. This is how the OCU derives every drone's route — from the rules, not a copy.
    """
    start = next_waypoint(drone_id=drone_id, at=maintenance(n), k=k, n=n, another_round=True)
    route = [start]
    at = next_waypoint(drone_id=drone_id, at=start, k=k, n=n, another_round=True)
    while at != start:
        route.append(at)
        if len(route) > 2 * n:  # pragma: no cover - the rules guarantee termination
            raise RuleError("rules did not close a cycle")
        at = next_waypoint(drone_id=drone_id, at=at, k=k, n=n, another_round=True)
    return route
