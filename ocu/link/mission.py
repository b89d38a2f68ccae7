"""Mission protocol client: push the waypoint table (or a fence) to a component, then verify it.

MAVLink mission protocol (upload): MISSION_COUNT, the receiver asks for each item with
MISSION_REQUEST_INT, we answer with MISSION_ITEM_INT, it ends with MISSION_ACK. Timeouts as
the spec's reference implementation: 1.5 s waiting for the first request or the ack, 250 ms
per item after that, five retries. Verification downloads the table again and compares every
item, so a wrong table is never taken for a right one.

An upload answers each request on the receiving thread: the endpoint the request came in on
checks its CRC (and signature), and sends the item at once, packed once for the table
(:meth:`ocu.link.endpoint.Endpoint.answer`); only what that fast path does not take (a link
without whole datagrams, an unknown sequence number) comes through the hub as a message.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.errors import MissionPushError
from ocu.link.address import SYSTEM_IDS
from ocu.link.endpoint import Endpoint, Message, answered
from ocu.link.frames import Packed
from ocu.link.hub import LinkHub

TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5
MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
WHAT = {MISSION: "waypoint table", FENCE: "fence", mavlink.MAV_MISSION_TYPE_RALLY: "rally points"}


#: frames that mean the same thing: the ``_INT`` variant only says how lat/lon travel.
#: ArduPilot stores waypoints in the plain frame and reads back frame 3 for an upload in 6.
SAME_FRAME: dict[int, int] = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


@dataclass(frozen=True, slots=True)
class Item:
    """One mission item as sent: lat/lon in degrees, altitude metres relative to home."""

    seq: int
    lat: float
    lon: float
    alt: float
    command: int = mavlink.MAV_CMD_NAV_WAYPOINT
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0  #: e.g. a fence vertex's vertex count; a waypoint's hold time

    def key(self) -> tuple[int, int, int, int, int, int, float]:
        """What must survive the round trip exactly (lat/lon as 1e-7 degrees, alt as mm; the
        frame by its meaning, see :data:`SAME_FRAME`)."""
        return (
            self.seq,
            self.command,
            SAME_FRAME.get(self.frame, self.frame),
            round(self.lat * 1e7),
            round(self.lon * 1e7),
            round(self.alt * 1000),
            self.param1,
        )


_ITEM = mavlink.MAVLink_mission_item_int_message
_pack_item: Callable[..., bytes] = _ITEM.unpacker.pack


def _item_payload(it: Item, target_system: int, compid: int, mission_type: int) -> bytes:
    """The MISSION_ITEM_INT payload :func:`_item_msg` packs (pymavlink's wire order)."""
    return _pack_item(
        it.param1, 0, 0, 0, round(it.lat * 1e7), round(it.lon * 1e7), float(it.alt),
        it.seq, it.command, target_system, compid, it.frame, 0, 1, mission_type,
    )  # fmt: skip


def packed_item(it: Item, target_system: int, compid: int, mission_type: int) -> Packed:
    """A mission item packed once: its frames are those of :func:`_item_msg`'s message."""
    return Packed(_ITEM.id, _ITEM.crc_extra, _item_payload(it, target_system, compid, mission_type))


def _item_msg(hub: LinkHub, sysid: int, compid: int, it: Item, mission_type: int) -> object:
    return hub.encode(
        "mission_item_int",
        sysid,
        compid,
        it.seq,
        it.frame,
        it.command,
        0,
        1,
        it.param1,
        0,
        0,
        0,
        round(it.lat * 1e7),
        round(it.lon * 1e7),
        float(it.alt),
        mission_type,
    )


class _Upload:
    """The upload state machine. Requests are answered on the receiving thread the moment they
    arrive (no thread switch per item); the caller only watches the clock for retries."""

    def __init__(
        self, hub: LinkHub, sysid: int, compid: int, items: list[Item], mission_type: int
    ) -> None:
        self.hub, self.sysid, self.compid, self.items = hub, sysid, compid, items
        self.mission_type = mission_type
        self._msgs: list[object | None] = [None] * len(items)  #: for the hub, made when needed
        self.done = threading.Event()
        self.error: MissionPushError | None = None
        self.highest = -1
        self.progress = 0  #: items sent so far (the caller's retry clock restarts on a change)

    def msg(self, seq: int) -> object:
        m = self._msgs[seq]
        if m is None:
            m = _item_msg(self.hub, self.sysid, self.compid, self.items[seq], self.mission_type)
            self._msgs[seq] = m
        return m

    def answerer(self, wire: int) -> Callable[[int], Packed | None]:
        """What an endpoint whose system id for this airframe is ``wire`` answers with (the
        hub's ``target_system`` rewrite for a link with an id offset, done at packing)."""
        items, mission_type, compid = self.items, self.mission_type, self.compid
        packs: list[Packed | None] = [None] * len(items)

        def answer(seq: int) -> Packed | None:
            if not 0 <= seq < len(packs):
                return None  # the message's delivery reports it (on_message)
            p = packs[seq]
            if p is None:
                p = packs[seq] = packed_item(items[seq], wire, compid, mission_type)
            if seq > self.highest:
                self.highest = seq
            self.progress += 1
            return p

        return answer

    def on_message(self, msg: Message) -> None:
        if getattr(msg, "mission_type", 0) != self.mission_type:
            return
        if msg.get_type() == "MISSION_ACK":
            if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                if self.highest < len(self.items) - 1:
                    return  # a stale ack of an earlier transfer
            else:
                if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                    return  # an out-of-order item: the transfer goes on
                name = mavlink.enums["MAV_MISSION_RESULT"][msg.type].name
                self.error = MissionPushError(
                    self.sysid,
                    self.compid,
                    None,
                    f"refused with {name}",
                    what=WHAT[self.mission_type],
                )
            self.done.set()
            return
        if answered(msg):
            return  # the endpoint it came in on has sent the item (Endpoint.answer)
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            self.error = MissionPushError(
                self.sysid,
                self.compid,
                seq,
                "requested an item that does not exist",
                what=WHAT[self.mission_type],
            )
            self.done.set()
            return
        self.hub.send(self.msg(seq), self.sysid)
        self.highest = max(self.highest, seq)
        self.progress += 1


def _links(hub: LinkHub, sysid: int) -> list[Endpoint]:
    """The endpoints whose system ids hold airframe ``sysid`` (where its requests may come)."""
    return [e for e in hub.endpoints if 0 < sysid - e.id_offset <= SYSTEM_IDS]


def upload(
    hub: LinkHub, sysid: int, compid: int, items: list[Item], *, mission_type: int = MISSION
) -> None:
    """Upload ``items`` (seq 0..N-1) to (sysid, compid); raises :class:`MissionPushError`."""
    up = _Upload(hub, sysid, compid, items, mission_type)
    w = hub.waiter(
        sysid,
        compid,
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
        callback=up.on_message,
    )
    fast: list[tuple[Endpoint, int, Callable[[int], Packed | None]]] = []
    try:
        for ep in _links(hub, sysid):
            wire = sysid - ep.id_offset
            fn = up.answerer(wire)
            ep.answer(wire, compid, mission_type, fn, hub.loads[ep].sent)  # the link's load
            fast.append((ep, wire, fn))
        count = hub.encode("mission_count", sysid, compid, len(items), mission_type)
        hub.send(count, sysid)
        silent = 0
        seen = 0
        while not up.done.wait(TIMEOUT_S if up.highest < 0 else ITEM_TIMEOUT_S):
            if up.progress != seen:
                seen = up.progress
                silent = 0
                continue
            silent += 1
            if silent > RETRIES:
                item = None if up.highest < 0 else up.highest + 1
                raise MissionPushError(
                    sysid,
                    compid,
                    item,
                    "no answer (timed out after retries)",
                    what=WHAT[mission_type],
                )
            if up.highest < 0:
                hub.send(count, sysid)
            else:  # our item or its answer was lost: resend it (a lost final ACK comes again)
                hub.send(up.msg(up.highest), sysid)
        if up.error is not None:
            raise up.error
    finally:
        for ep, wire, fn in fast:
            ep.stop_answering(wire, compid, mission_type, fn)
        hub.drop(w)


class _Download:
    """Read-back: each item received asks for the next one on the receiving thread."""

    def __init__(self, hub: LinkHub, sysid: int, compid: int, mission_type: int) -> None:
        self.hub, self.sysid, self.compid = hub, sysid, compid
        self.mission_type = mission_type
        self.count: int | None = None
        self.items: dict[int, Item] = {}
        self.done = threading.Event()
        self.activity = threading.Event()

    def request(self, seq: int) -> None:
        self.hub.send(
            self.hub.encode(
                "mission_request_int",
                self.sysid,
                self.compid,
                seq,
                self.mission_type,
            ),
            self.sysid,
        )

    def next_missing(self) -> int | None:
        assert self.count is not None
        return next((s for s in range(self.count) if s not in self.items), None)

    def on_message(self, msg: Message) -> None:
        if getattr(msg, "mission_type", 0) != self.mission_type:
            return
        if msg.get_type() == "MISSION_COUNT":
            if self.count is None:
                self.count = int(msg.count)
                self.activity.set()
                if self.count == 0:
                    self.done.set()
                else:
                    self.request(0)
            return
        seq = int(msg.seq)
        if self.count is None or seq in self.items or not 0 <= seq < self.count:
            return
        self.items[seq] = Item(
            seq=seq,
            lat=msg.x / 1e7,
            lon=msg.y / 1e7,
            alt=float(msg.z),
            command=int(msg.command),
            frame=int(msg.frame),
            param1=float(msg.param1),
        )
        self.activity.set()
        nxt = (
            seq + 1 if seq + 1 < self.count and seq + 1 not in self.items else (self.next_missing())
        )
        if nxt is None:
            self.done.set()
        else:
            self.request(nxt)


def download(hub: LinkHub, sysid: int, compid: int, *, mission_type: int = MISSION) -> list[Item]:
    """Read the mission (or the plan of ``mission_type``) of (sysid, compid) back."""
    dl = _Download(hub, sysid, compid, mission_type)
    w = hub.waiter(sysid, compid, "MISSION_COUNT", "MISSION_ITEM_INT", callback=dl.on_message)
    try:
        req_list = hub.encode("mission_request_list", sysid, compid, mission_type)
        hub.send(req_list, sysid)
        silent = 0
        while not dl.done.wait(TIMEOUT_S if dl.count is None else ITEM_TIMEOUT_S):
            if dl.activity.is_set():
                dl.activity.clear()
                silent = 0
                continue
            silent += 1
            if silent > RETRIES:
                item = None if dl.count is None else dl.next_missing()
                raise MissionPushError(
                    sysid, compid, item, "not returned on read-back", what=WHAT[mission_type]
                )
            if dl.count is None:
                hub.send(req_list, sysid)
            else:
                missing = dl.next_missing()
                if missing is not None:
                    dl.request(missing)
        hub.send(
            hub.encode(
                "mission_ack",
                sysid,
                compid,
                mavlink.MAV_MISSION_ACCEPTED,
                mission_type,
            ),
            sysid,
        )
        return [dl.items[s] for s in sorted(dl.items)]
    finally:
        hub.drop(w)


def push_and_verify(
    hub: LinkHub,
    sysid: int,
    compid: int,
    items: list[Item],
    *,
    home_replaced: bool = False,
    mission_type: int = MISSION,
) -> float:
    """Upload, read back, compare item by item. Returns the seconds it took.

    ``home_replaced``: the receiver is an ArduPilot autopilot, which keeps its own home in
    seq 0, so seq 0 is not compared.
    """
    t0 = time.monotonic()
    upload(hub, sysid, compid, items, mission_type=mission_type)
    back = download(hub, sysid, compid, mission_type=mission_type)
    if len(back) != len(items):
        raise MissionPushError(
            sysid,
            compid,
            None,
            f"read back {len(back)} items instead of {len(items)}",
            what=WHAT[mission_type],
        )
    for mine, theirs in zip(items, back, strict=True):
        if home_replaced and mine.seq == 0:
            continue
        if mine.key() != theirs.key():
            raise MissionPushError(
                sysid,
                compid,
                mine.seq,
                f"read back differs: sent {mine}, got {theirs}",
                what=WHAT[mission_type],
            )
    return time.monotonic() - t0
