"""Mission protocol client: push the waypoint table to a component, then verify it.

MAVLink mission protocol (upload): MISSION_COUNT, the receiver asks for each item with
MISSION_REQUEST_INT, we answer with MISSION_ITEM_INT, it ends with MISSION_ACK. Timeouts as
the spec's reference implementation: 1.5 s waiting for the first request or the ack, 250 ms
per item after that, five retries. Verification downloads the table again and compares every
item, so a wrong table is never taken for a right one.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.errors import OcuError
from ocu.link.endpoint import Message
from ocu.link.hub import LinkHub

TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5


class MissionPushError(OcuError):
    """A table push failed: names the system, component and item."""

    def __init__(self, sysid: int, compid: int, item: int | None, reason: str) -> None:
        where = f"item {item}" if item is not None else "the table"
        super().__init__(
            f"pushing the waypoint table to system {sysid} component {compid}: {where}: {reason}"
        )
        self.sysid, self.compid, self.item, self.reason = sysid, compid, item, reason


@dataclass(frozen=True, slots=True)
class Item:
    """One mission item as sent: lat/lon in degrees, altitude metres relative to home."""

    seq: int
    lat: float
    lon: float
    alt: float
    command: int = mavlink.MAV_CMD_NAV_WAYPOINT
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def key(self) -> tuple[int, int, int, int, int, int]:
        """What must survive the round trip exactly (lat/lon as 1e-7 degrees, alt as mm)."""
        return (
            self.seq,
            self.command,
            self.frame,
            round(self.lat * 1e7),
            round(self.lon * 1e7),
            round(self.alt * 1000),
        )


def _item_msg(hub: LinkHub, sysid: int, compid: int, it: Item) -> object:
    return hub.encode(
        "mission_item_int",
        sysid,
        compid,
        it.seq,
        it.frame,
        it.command,
        0,
        1,
        0,
        0,
        0,
        0,
        round(it.lat * 1e7),
        round(it.lon * 1e7),
        float(it.alt),
        mavlink.MAV_MISSION_TYPE_MISSION,
    )


def upload(hub: LinkHub, sysid: int, compid: int, items: list[Item]) -> None:
    """Upload ``items`` (seq 0..N-1) to (sysid, compid); raises :class:`MissionPushError`."""
    w = hub.waiter(sysid, compid, "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
    try:
        count = hub.encode(
            "mission_count", sysid, compid, len(items), mavlink.MAV_MISSION_TYPE_MISSION
        )
        tries = 0
        hub.send(count, sysid)
        sent: set[int] = set()
        timeout = TIMEOUT_S
        while True:
            msg = hub.next(w, timeout)
            if msg is None:
                tries += 1
                if tries > RETRIES:
                    raise MissionPushError(
                        sysid,
                        compid,
                        None if not sent else max(sent) + 1,
                        "no answer (timed out after retries)",
                    )
                if not sent:
                    hub.send(count, sysid)
                continue
            mtype = msg.get_type()
            if mtype == "MISSION_ACK":
                if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
                    continue
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    if len(sent) < len(items) and items:
                        continue  # a stale ack from an earlier transfer
                    return
                name = mavlink.enums["MAV_MISSION_RESULT"][msg.type].name
                raise MissionPushError(sysid, compid, None, f"refused with {name}")
            if getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_MISSION:
                continue
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                raise MissionPushError(sysid, compid, seq, "requested an item that does not exist")
            hub.send(_item_msg(hub, sysid, compid, items[seq]), sysid)
            sent.add(seq)
            tries = 0
            timeout = ITEM_TIMEOUT_S * 4 if len(sent) < len(items) else TIMEOUT_S
    finally:
        hub.drop(w)


def _item_no(seq: int) -> Callable[[Message], bool]:
    return lambda m: bool(m.get_type() == "MISSION_ITEM_INT" and m.seq == seq)


def download(hub: LinkHub, sysid: int, compid: int) -> list[Item]:
    """Read the mission of (sysid, compid) back."""
    w = hub.waiter(sysid, compid, "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK")
    try:
        req_list = hub.encode(
            "mission_request_list", sysid, compid, mavlink.MAV_MISSION_TYPE_MISSION
        )
        count_msg = None
        for _ in range(RETRIES + 1):
            hub.send(req_list, sysid)
            count_msg = hub.next(w, TIMEOUT_S, lambda m: m.get_type() == "MISSION_COUNT")
            if count_msg is not None:
                break
        if count_msg is None:
            raise MissionPushError(sysid, compid, None, "no MISSION_COUNT on read-back")
        items: list[Item] = []
        for seq in range(int(count_msg.count)):
            got = None
            for _ in range(RETRIES + 1):
                hub.send(
                    hub.encode(
                        "mission_request_int", sysid, compid, seq, mavlink.MAV_MISSION_TYPE_MISSION
                    ),
                    sysid,
                )
                got = hub.next(
                    w,
                    ITEM_TIMEOUT_S * 4,
                    _item_no(seq),
                )
                if got is not None:
                    break
            if got is None:
                raise MissionPushError(sysid, compid, seq, "not returned on read-back")
            items.append(
                Item(
                    seq=seq,
                    lat=got.x / 1e7,
                    lon=got.y / 1e7,
                    alt=float(got.z),
                    command=int(got.command),
                    frame=int(got.frame),
                )
            )
        hub.send(
            hub.encode(
                "mission_ack",
                sysid,
                compid,
                mavlink.MAV_MISSION_ACCEPTED,
                mavlink.MAV_MISSION_TYPE_MISSION,
            ),
            sysid,
        )
        return items
    finally:
        hub.drop(w)


def push_and_verify(
    hub: LinkHub, sysid: int, compid: int, items: list[Item], *, home_replaced: bool = False
) -> float:
    """Upload, read back, compare item by item. Returns the seconds it took.

    ``home_replaced``: the receiver is an ArduPilot autopilot, which keeps its own home in
    seq 0, so seq 0 is not compared.
    """
    t0 = time.monotonic()
    upload(hub, sysid, compid, items)
    back = download(hub, sysid, compid)
    if len(back) != len(items):
        raise MissionPushError(
            sysid, compid, None, f"read back {len(back)} items instead of {len(items)}"
        )
    for mine, theirs in zip(items, back, strict=True):
        if home_replaced and mine.seq == 0:
            continue
        if mine.key() != theirs.key():
            raise MissionPushError(
                sysid, compid, mine.seq, f"read back differs: sent {mine}, got {theirs}"
            )
    return time.monotonic() - t0
