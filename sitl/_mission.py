"""Mission storage and the mission protocol server (upload, download, clear, partial write).

Follows the MAVLink mission protocol as ArduPilot serves it: the vehicle requests items one by
one with MISSION_REQUEST_INT, re-requests after 1 s of silence, cancels the upload after 8 s
(MAV_MISSION_OPERATION_CANCELLED), and answers items out of sequence with
MAV_MISSION_INVALID_SEQUENCE (a duplicate of the previous item is just re-requested, as PX4
does). Mission, fence and rally plans are stored separately. For ``MAV_MISSION_TYPE_MISSION``
item 0 is home: a download returns the vehicle's current home there, as ArduPilot does.
Protocol timeouts run on wall-clock time, not simulated time.
"""

from __future__ import annotations

import logging
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._link import Channel

log = logging.getLogger("sitl.mission")

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
MAX_ITEMS = {MISSION: 2000, FENCE: 200, RALLY: 50}
REQUEST_RETRY_S = 1.0
UPLOAD_TIMEOUT_S = 8.0

GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}  # GLOBAL, RELATIVE_ALT, *_INT, TERRAIN_ALT(_INT)
OK_FRAMES = GLOBAL_FRAMES | {2}  # MAV_FRAME_MISSION for DO_/CONDITION_ items
FENCE_COMMANDS = {5000, 5001, 5002, 5003, 5004}
RALLY_COMMANDS = {5100}
MISSION_COMMANDS = {
    16, 17, 18, 19, 20, 21, 22, 30, 31, 82, 83, 92, 93, 94, 112, 113, 114, 115, 159,
    177, 178, 179, 181, 183, 184, 189, 191, 193, 194, 195, 196, 197, 200, 201, 202,
    203, 205, 206, 207, 208, 211, 212, 214, 215, 216, 217, 218, 219, 220, 222, 223,
    2000, 2001, 2500, 2501, 3000, 42600,
}  # fmt: skip
NAV_WITH_POSITION = {16, 17, 18, 19, 21, 22, 31, 82}


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One stored item (MISSION_ITEM_INT fields; x/y are degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    mission_type: int = MISSION

    def message(self, target: tuple[int, int], current: bool) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_mission_item_int_message(
            target[0], target[1], self.seq, self.frame, self.command, int(current),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type,
        )  # fmt: skip

    def float_message(self, target: tuple[int, int], current: bool) -> mavlink.MAVLink_message:
        scale = 1e-7 if self.frame in GLOBAL_FRAMES else 1.0
        return mavlink.MAVLink_mission_item_message(
            target[0], target[1], self.seq, self.frame, self.command, int(current),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x * scale, self.y * scale, self.z, self.mission_type,
        )  # fmt: skip


def item_from_message(msg: mavlink.MAVLink_message) -> MissionItem:
    """MISSION_ITEM_INT or MISSION_ITEM (float lat/lon) → :class:`MissionItem`."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1.0
        x, y = round(x * scale), round(y * scale)
    return MissionItem(
        seq=msg.seq, frame=msg.frame, command=msg.command, param1=msg.param1,
        param2=msg.param2, param3=msg.param3, param4=msg.param4, x=int(x), y=int(y),
        z=msg.z, autocontinue=msg.autocontinue, mission_type=msg.mission_type,
    )  # fmt: skip


def plan_id(items: list[MissionItem]) -> int:
    """A 32-bit id of a plan's content (CRC-32 of the packed items); 0 for an empty plan."""
    crc = 0
    for it in items:
        packed = struct.pack(
            "<HBHffffiif", it.seq, it.frame, it.command, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z,
        )  # fmt: skip
        crc = zlib.crc32(packed, crc)
    return crc if items else 0


def check_item(item: MissionItem, mission_type: int) -> int:
    """MAV_MISSION_RESULT for storing ``item`` in a plan of ``mission_type``."""
    allowed = {FENCE: FENCE_COMMANDS, RALLY: RALLY_COMMANDS}.get(mission_type, MISSION_COMMANDS)
    if item.mission_type != mission_type:
        return int(mavlink.MAV_MISSION_INVALID)
    if item.command not in allowed:
        return int(mavlink.MAV_MISSION_UNSUPPORTED)
    if item.frame not in OK_FRAMES:
        return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    if item.frame in GLOBAL_FRAMES and (item.command in NAV_WITH_POSITION or mission_type != 0):
        if not -900_000_000 <= item.x <= 900_000_000:
            return int(mavlink.MAV_MISSION_INVALID_PARAM5_X)
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return int(mavlink.MAV_MISSION_INVALID_PARAM6_Y)
    return int(mavlink.MAV_MISSION_ACCEPTED)


@dataclass(slots=True)
class _Upload:
    mission_type: int
    source: tuple[int, int]
    channel: Channel
    first: int
    last: int
    expected: int
    items: list[MissionItem]
    partial: bool
    last_rx: float
    last_request: float


Reply = Callable[[mavlink.MAVLink_message, Channel], None]


class MissionServer:
    """Stores the three plans of one vehicle and serves the mission protocol."""

    def __init__(
        self,
        *,
        reply: Reply,
        clock: Callable[[], float],
        home_item: Callable[[], MissionItem],
        current_seq: Callable[[], int],
        on_change: Callable[[int], None],
        running: Callable[[], bool],
    ) -> None:
        self.plans: dict[int, list[MissionItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self._reply = reply
        self._clock = clock
        self._home_item = home_item
        self._current_seq = current_seq
        self._on_change = on_change
        self._running = running
        self._upload: _Upload | None = None
        self._done: tuple[int, tuple[int, int], int, float] | None = None  # type, src, last, t

    def items(self, mission_type: int = MISSION) -> list[MissionItem]:
        return list(self.plans[mission_type])

    def plan_id(self, mission_type: int = MISSION) -> int:
        return plan_id(self.plans[mission_type])

    @property
    def receiving(self) -> bool:
        return self._upload is not None

    # ------------------------------------------------------------------------ dispatch
    def handle(self, msg: mavlink.MAVLink_message, ch: Channel) -> bool:
        """Handle a mission-protocol message; False if ``msg`` is not one."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = _HANDLERS.get(kind)
        if handler is None:
            return False
        mission_type = getattr(msg, "mission_type", MISSION)
        if mission_type not in self.plans:
            self._ack(ch, src, mission_type, mavlink.MAV_MISSION_UNSUPPORTED)
            return True
        handler(self, msg, ch, src, mission_type)
        return True

    def _ack(self, ch: Channel, dst: tuple[int, int], mission_type: int, result: int) -> None:
        self._reply(mavlink.MAVLink_mission_ack_message(dst[0], dst[1], result, mission_type), ch)

    # --------------------------------------------------------------------------- upload
    def _count(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        up = self._upload
        if up is not None and up.source != src:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        if msg.count > MAX_ITEMS[mt]:
            self._upload = None
            self._ack(ch, src, mt, mavlink.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._upload = None
            self._commit(mt, [])
            self._ack(ch, src, mt, mavlink.MAV_MISSION_ACCEPTED)
            return
        now = self._clock()
        self._upload = _Upload(mt, src, ch, 0, msg.count - 1, 0, [], False, now, now)
        self._request_next()

    def _partial(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        count = len(self.plans[mt])
        start, end = msg.start_index, msg.end_index
        if end == -1:
            end = count - 1
        if self._upload is not None and self._upload.source != src:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        if not (0 <= start <= end < count):
            self._ack(ch, src, mt, mavlink.MAV_MISSION_ERROR)
            return
        now = self._clock()
        self._upload = _Upload(mt, src, ch, start, end, start, [], True, now, now)
        self._request_next()

    def _request_next(self) -> None:
        up = self._upload
        assert up is not None
        up.last_request = self._clock()
        self._reply(
            mavlink.MAVLink_mission_request_int_message(
                up.source[0], up.source[1], up.expected, up.mission_type
            ),
            up.channel,
        )

    def _item(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        up = self._upload
        if up is None or up.mission_type != mt:
            done = self._done
            if done and done[0] == mt and done[1] == src and done[2] == msg.seq:
                self._ack(ch, src, mt, mavlink.MAV_MISSION_ACCEPTED)  # our ACK was lost
            else:
                self._ack(ch, src, mt, mavlink.MAV_MISSION_ERROR)
            return
        if src != up.source:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        if msg.seq != up.expected:
            if msg.seq == up.expected - 1:
                self._request_next()  # duplicate of the previous item
            else:
                self._ack(ch, src, mt, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = item_from_message(msg)
        result = check_item(item, mt)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._upload = None
            self._ack(ch, src, mt, result)
            return
        up.items.append(item)
        up.last_rx = self._clock()
        up.expected += 1
        if up.expected <= up.last:
            self._request_next()
            return
        self._upload = None
        if up.partial:
            merged = list(self.plans[mt])
            for it in up.items:
                merged[it.seq] = it
            self._commit(mt, merged)
        else:
            self._commit(mt, up.items)
        self._done = (mt, src, up.last, self._clock())
        self._ack(ch, src, mt, mavlink.MAV_MISSION_ACCEPTED)

    def _commit(self, mt: int, items: list[MissionItem]) -> None:
        self.plans[mt] = [replace(it, seq=i) for i, it in enumerate(items)]
        self._on_change(mt)

    def poll(self) -> None:
        """Retry or cancel a stalled upload (call often; cheap when idle)."""
        up = self._upload
        if up is None:
            return
        now = self._clock()
        if now - up.last_rx > UPLOAD_TIMEOUT_S:
            self._upload = None
            log.info("mission upload from %s timed out", up.source)
            self._ack(
                up.channel, up.source, up.mission_type, mavlink.MAV_MISSION_OPERATION_CANCELLED
            )
        elif now - up.last_request > REQUEST_RETRY_S:
            self._request_next()

    # ------------------------------------------------------------------------- download
    def _request_list(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        if self._upload is not None:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        count = len(self.plans[mt])
        if mt == MISSION:
            count = max(count, 1)  # item 0, home, is always there
        self._reply(mavlink.MAVLink_mission_count_message(src[0], src[1], count, mt), ch)

    def _request(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        if self._upload is not None:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        plan = self.plans[mt]
        if mt == MISSION and msg.seq == 0:
            item = self._home_item()
        elif 0 <= msg.seq < len(plan):
            item = plan[msg.seq]
        else:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        current = mt == MISSION and msg.seq == self._current_seq()
        if msg.get_type() == "MISSION_REQUEST":
            self._reply(item.float_message(src, current), ch)
        else:
            self._reply(item.message(src, current), ch)

    def _clear(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        if self._upload is not None or (mt == MISSION and self._running()):
            self._ack(ch, src, mt, mavlink.MAV_MISSION_ERROR)  # ArduPilot: not while running
            return
        self._commit(mt, [])
        self._ack(ch, src, mt, mavlink.MAV_MISSION_ACCEPTED)

    def _ack_in(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        """The GCS ends a download with MISSION_ACK; nothing to do."""


_HANDLERS: dict[str, Callable[..., None]] = {
    "MISSION_COUNT": MissionServer._count,
    "MISSION_WRITE_PARTIAL_LIST": MissionServer._partial,
    "MISSION_ITEM_INT": MissionServer._item,
    "MISSION_ITEM": MissionServer._item,
    "MISSION_REQUEST_LIST": MissionServer._request_list,
    "MISSION_REQUEST_INT": MissionServer._request,
    "MISSION_REQUEST": MissionServer._request,
    "MISSION_CLEAR_ALL": MissionServer._clear,
    "MISSION_ACK": MissionServer._ack_in,
}
