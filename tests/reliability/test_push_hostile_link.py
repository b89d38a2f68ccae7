"""Waypoint-table push over a hostile link: the stand-in's GCS link drops 30 % of packets and
duplicates, reorders and corrupts 10 % (each direction). Every push either returns with the
table verified — and a clean read-back afterwards shows exactly that table on the vehicle —
or raises :class:`MissionPushError`. Never a silently wrong table."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

from ocu.demo import free_udp_ports
from ocu.errors import MissionPushError
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, download, push_and_verify
from sitl import Swarm

PUSHES = 6
ITEMS = 10
HOSTILE = {"drop": 30.0, "duplicate": 10.0, "reorder": 10.0, "corrupt": 10.0}


@pytest.fixture
def vehicle_and_hub() -> Iterator[tuple[Swarm, LinkHub]]:
    (out,) = free_udp_ports(1)
    swarm = Swarm(
        vehicles=1, home="40.0,-74.0", base_port=0, speedup=5.0, out=[f"127.0.0.1:{out}"], seed=6
    ).start()
    hub = LinkHub([f"udpin:127.0.0.1:{out}"]).start()
    try:
        deadline = time.monotonic() + 10.0
        while 1 not in hub.systems():
            assert time.monotonic() < deadline, "the vehicle was never heard"
            time.sleep(0.05)
        yield swarm, hub
    finally:
        hub.close()
        swarm.stop()


def _table(push: int, items: int = ITEMS) -> list[Item]:
    """A different table each push, so a stale one on the vehicle cannot pass for the new."""
    return [
        Item(
            seq=i,
            lat=40.0 + i * 1e-5 + push * 1e-6,
            lon=-74.0 + i * 2e-5,
            alt=30.0 + i + push * 0.5,
        )
        for i in range(items)
    ]


def _clean_read_back(swarm: Swarm, hub: LinkHub) -> list[Item]:
    swarm.clear_link_faults(1, "gcs")
    try:
        return download(hub, 1, 1)
    finally:
        swarm.set_link_fault(1, "gcs", **HOSTILE)


def _pushes(swarm: Swarm, hub: LinkHub, *, pushes: int, items: int, budget_s: float) -> int:
    """Push up to ``pushes`` tables within ``budget_s``; returns how many were verified."""
    faults = swarm.set_link_fault(1, "gcs", **HOSTILE)
    assert faults["drop"] == 30.0 and faults["corrupt"] == 10.0
    verified, reported, seconds = 0, 0, []
    start = time.monotonic()
    for push in range(pushes):
        if push > 0 and time.monotonic() - start > budget_s:
            break
        table = _table(push, items)
        t0 = time.monotonic()
        try:
            push_and_verify(hub, 1, 1, table, home_replaced=True)
        except MissionPushError as exc:  # reported: the only other allowed outcome
            reported += 1
            assert "system 1 component 1" in str(exc)
            print(f"push {push}: reported: {exc}")
            continue
        seconds.append(time.monotonic() - t0)
        verified += 1
        back = _clean_read_back(swarm, hub)  # what the vehicle really holds
        assert len(back) == len(table), f"push {push}"
        assert [b.key() for b in back[1:]] == [i.key() for i in table[1:]], f"push {push}"
    print(
        f"\nhostile link {HOSTILE}, {items} items: {verified} of {verified + reported} pushes "
        f"verified exact, {reported} reported failed; verified pushes took "
        f"{min(seconds, default=0):.1f}-{max(seconds, default=0):.1f} s; "
        f"{time.monotonic() - start:.0f} s in all"
    )
    assert verified + reported >= 1
    return verified


def test_push_is_exact_or_reported_over_a_hostile_link(
    vehicle_and_hub: tuple[Swarm, LinkHub],
) -> None:
    swarm, hub = vehicle_and_hub
    _pushes(swarm, hub, pushes=PUSHES, items=ITEMS, budget_s=40.0)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_many_pushes_over_a_hostile_link(vehicle_and_hub: tuple[Swarm, LinkHub]) -> None:
    """The long version (``-m slow``): 20 tables of 20 items; the success rate goes in the note."""
    swarm, hub = vehicle_and_hub
    assert _pushes(swarm, hub, pushes=20, items=20, budget_s=480.0) >= 1


def test_a_push_over_a_cut_link_is_reported(vehicle_and_hub: tuple[Swarm, LinkHub]) -> None:
    """The other side of the contract: nothing gets through, and the caller is told so."""
    swarm, hub = vehicle_and_hub
    swarm.set_link_fault(1, "gcs", cut=True)
    with pytest.raises(MissionPushError, match="system 1 component 1"):
        push_and_verify(hub, 1, 1, _table(99), home_replaced=True)
