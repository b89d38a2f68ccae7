"""The five flying rules: the worked example and the decomposition theorems, for many (k, n)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_rules import (
    Level,
    Rule,
    RuleError,
    Waypoint,
    cycle,
    high_owner,
    low_owner,
    maintenance,
    next_step,
)

swarms = st.integers(min_value=3, max_value=40).flatmap(
    lambda k: st.tuples(st.just(k), st.integers(min_value=2, max_value=12).map(lambda q: q * k))
)


def _arcs(route: list[Waypoint], n: int) -> list[tuple[int, int]]:
    """Arcs of G_n(1, k-1) flown by a cyclic route: (tail vertex, head vertex)."""
    return [(a.vertex, b.vertex) for a, b in zip(route, route[1:] + route[:1], strict=True)]


def test_worked_example_drone_0_of_g6_1_2() -> None:
    route = cycle(drone_id=0, k=3, n=6)
    assert [str(w) for w in route] == ["0^1", "1^2", "3^1", "4^2"]
    assert next_step(drone_id=0, at=route[-1], k=3, n=6, another_round=True).to == route[0]


def test_launch_and_return_at_home_vertex() -> None:
    pad = maintenance(6)
    assert next_step(drone_id=2, at=pad, k=3, n=6, another_round=True).to == Waypoint(2, Level.LOW)
    home = Waypoint(2, Level.LOW)
    going = next_step(drone_id=2, at=home, k=3, n=6, another_round=True)
    assert (going.to, going.rule) == (Waypoint(3, Level.HIGH), Rule.ANOTHER_ROUND)
    back = next_step(drone_id=2, at=home, k=3, n=6, another_round=False)
    assert (back.to, back.rule) == (pad, Rule.RETURN)


def test_energy_only_matters_at_home_vertex() -> None:
    at = Waypoint(5, Level.LOW)  # drone 2's, but not its home vertex
    for energy in (True, False):
        step = next_step(drone_id=2, at=at, k=3, n=6, another_round=energy)
        assert (step.to, step.rule) == (Waypoint(0, Level.HIGH), Rule.CLIMB)


def test_wraps_mod_n_not_mod_k() -> None:
    # the paper's "mod k" erratum: from 7^1 (drone 3 of k=4, n=8) a1 goes to 0^2, not to (7+1)%4
    assert next_step(drone_id=3, at=Waypoint(7, Level.LOW), k=4, n=8, another_round=True).to == (
        Waypoint(0, Level.HIGH)
    )
    assert next_step(drone_id=2, at=Waypoint(7, Level.HIGH), k=4, n=8, another_round=True).to == (
        Waypoint(2, Level.LOW)
    )


@pytest.mark.parametrize(
    ("k", "n", "message"),
    [(2, 4, "at least 3"), (4, 4, "must exceed"), (4, 10, "does not divide")],
)
def test_inadmissible_swarms_are_refused(k: int, n: int, message: str) -> None:
    with pytest.raises(RuleError, match=message):
        cycle(drone_id=0, k=k, n=n)


def test_waypoints_of_other_drones_are_refused() -> None:
    with pytest.raises(RuleError, match="belongs to drone 1"):
        next_step(drone_id=0, at=Waypoint(1, Level.LOW), k=3, n=6, another_round=True)
    with pytest.raises(RuleError, match="belongs to drone 0"):
        next_step(drone_id=2, at=Waypoint(1, Level.HIGH), k=3, n=6, another_round=True)
    with pytest.raises(RuleError, match="outside"):
        next_step(drone_id=3, at=maintenance(6), k=3, n=6, another_round=True)


@given(swarms)
def test_cycles_decompose_the_circulant(kn: tuple[int, int]) -> None:
    k, n = kn
    routes = [cycle(drone_id=i, k=k, n=n) for i in range(k)]
    arcs = [arc for r in routes for arc in _arcs(r, n)]
    # k cycles of equal length 2n/k, arc-disjoint, covering all 2n arcs of G_n(1, k-1)
    assert all(len(r) == 2 * n // k for r in routes)
    expected = {(j, (j + 1) % n) for j in range(n)} | {(j, (j + k - 1) % n) for j in range(n)}
    assert len(arcs) == len(set(arcs)) == 2 * n
    assert set(arcs) == expected
    # alternate a1 (climb L->H) and a2 (descend H->L)
    for r in routes:
        assert [w.level for w in r] == [Level.LOW, Level.HIGH] * (len(r) // 2)


@given(swarms)
def test_every_waypoint_has_one_drone_and_vertices_two(kn: tuple[int, int]) -> None:
    k, n = kn
    users: dict[Waypoint, set[int]] = {}
    for i in range(k):
        for w in cycle(drone_id=i, k=k, n=n):
            users.setdefault(w, set()).add(i)
    assert len(users) == 2 * n
    assert all(len(u) == 1 for u in users.values())
    for j in range(n):
        low = users[Waypoint(j, Level.LOW)]
        high = users[Waypoint(j, Level.HIGH)]
        assert low == {j % k} == {low_owner(j, k=k)}
        assert high == {(j - 1) % k} == {high_owner(j, k=k)}
        assert low != high  # losing any one drone leaves every vertex covered
