"""Mission storage and the mission protocol server (upload, download, clear, partial write).

Follows the MAVLink mission protocol as ArduCopter 4.5.5 serves it (MissionItemProtocol):

- upload: the vehicle asks for each item with MISSION_REQUEST (not _INT; MISSION_ITEM_INT
  answers are fine), asks again after 1 s of silence and cancels after 8 s without an item
  (MAV_MISSION_OPERATION_CANCELLED, "Mission upload timeout"); these are *simulated* seconds,
  as ArduPilot's clock is in SITL. An item out of sequence (a duplicate too) is answered with
  MAV_MISSION_INVALID_SEQUENCE and the upload goes on; a bad item ends it with the item's
  error (:func:`sitl._mission_items.stored_item`). A mission upload is not atomic: MISSION_COUNT
  truncates the stored mission to the new count and each accepted item replaces the stored
  one at once, so an aborted upload leaves a mix. MISSION_COUNT 0 clears the mission.
- download: MISSION_COUNT is the number of stored items (0 for a cleared or never-uploaded
  mission); item 0 of the mission always reads back as the current home (zeros before the EKF
  has set it), even when the count is 0; a request past the end gets MAV_MISSION_ERROR.
- items read back as ArduPilot stores them (frames, parameters: :mod:`sitl._mission_items`).

Mission, fence and rally plans are stored separately (fence and rally uploads are atomic; a
fence is checked whole before it replaces the old one, :func:`sitl._fence.validate`).
"""

from __future__ import annotations

import logging
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._fence import validate as validate_fence
from sitl._link import Channel
from sitl._mission_items import FENCE, MISSION, RALLY, MissionItem, item_from_message, stored_item

log = logging.getLogger("sitl.mission")

__all__ = ["FENCE", "MISSION", "RALLY", "MissionItem", "MissionServer", "plan_id"]

MAX_ITEMS = {MISSION: 650, FENCE: 70, RALLY: 50}  # ArduCopter SITL: "Only 650 items ..."
REQUEST_RETRY_S = 1.0
UPLOAD_TIMEOUT_S = 8.0
INFO = mavlink.MAV_SEVERITY_INFO
WARNING = mavlink.MAV_SEVERITY_WARNING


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


@dataclass(slots=True)
class _Upload:
    mission_type: int
    source: tuple[int, int]
    channel: Channel
    expected: int
    last: int
    items: list[MissionItem]  # atomic uploads (fence, rally): held until the last item
    partial: bool
    last_rx: float
    last_request: float

    @property
    def atomic(self) -> bool:
        return bool(self.mission_type != MISSION)


Reply = Callable[[mavlink.MAVLink_message, Channel], None]
Text = Callable[[int, str], None]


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
        text: Text | None = None,
        on_busy: Callable[[MissionServer, bool], None] | None = None,
    ) -> None:
        self.plans: dict[int, list[MissionItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self._reply = reply
        self._clock = clock
        self._home_item = home_item
        self._current_seq = current_seq
        self._on_change = on_change
        self._running = running
        self._text = text
        self._on_busy = on_busy
        self._upload: _Upload | None = None

    def items(self, mission_type: int = MISSION) -> list[MissionItem]:
        return list(self.plans[mission_type])

    def plan_id(self, mission_type: int = MISSION) -> int:
        return plan_id(self.plans[mission_type])

    @property
    def receiving(self) -> bool:
        return self._upload is not None

    def _set_upload(self, up: _Upload | None) -> None:
        busy = self._upload is not None
        self._upload = up
        if self._on_busy is not None and busy != (up is not None):
            self._on_busy(self, up is not None)

    def _say(self, severity: int, text: str) -> None:
        if self._text is not None:
            self._text(severity, text)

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
            self._set_upload(None)
            self._ack(ch, src, mt, mavlink.MAV_MISSION_NO_SPACE)
            self._say(WARNING, f"Only {MAX_ITEMS[mt]} items are supported")
            return
        if mt == MISSION and len(self.plans[mt]) > msg.count:
            self._commit(mt, self.plans[mt][: msg.count])  # ArduPilot truncates at once
        if msg.count == 0:
            self._set_upload(None)
            self._commit(mt, [])
            self._complete(ch, src, mt)
            return
        now = self._clock()
        self._set_upload(_Upload(mt, src, ch, 0, msg.count - 1, [], False, now, now))
        self._request_next()

    def _partial(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        count = len(self.plans[mt])
        start, end = msg.start_index, msg.end_index
        if self._upload is not None and self._upload.source != src:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        if not (0 <= start <= end and end <= count):
            self._say(WARNING, "Flight plan update rejected")
            self._ack(ch, src, mt, mavlink.MAV_MISSION_ERROR)
            return
        now = self._clock()
        self._set_upload(_Upload(mt, src, ch, start, end, [], True, now, now))
        self._request_next()

    def _request_next(self) -> None:
        up = self._upload
        assert up is not None
        up.last_request = self._clock()
        self._reply(
            mavlink.MAVLink_mission_request_message(
                up.source[0], up.source[1], up.expected, up.mission_type
            ),
            up.channel,
        )

    def _item(
        self, msg: mavlink.MAVLink_message, ch: Channel, src: tuple[int, int], mt: int
    ) -> None:
        up = self._upload
        if up is None or up.mission_type != mt:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_ERROR)
            return
        if msg.seq != up.expected:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        if src != up.source:
            self._ack(ch, src, mt, mavlink.MAV_MISSION_DENIED)
            return
        result, item = stored_item(item_from_message(msg), mt)
        if item is None:
            self._set_upload(None)
            if not up.atomic:
                self._on_change(mt)  # what was stored so far stays
            self._ack(ch, src, mt, result)
            return
        up.last_rx = self._clock()
        if up.atomic:
            up.items.append(item)
        else:
            self._store(mt, item)
        up.expected += 1
        if up.expected <= up.last:
            self._request_next()
            return
        self._set_upload(None)
        if up.atomic:
            merged = list(self.plans[mt]) if up.partial else []
            for it in up.items:
                if it.seq < len(merged):
                    merged[it.seq] = it
                else:
                    merged.append(it)
            wrong = validate_fence(merged) if mt == FENCE else []
            if wrong:  # ArduCopter keeps the fence it had
                for text in wrong:
                    self._say(WARNING, text)
                self._ack(ch, src, mt, mavlink.MAV_MISSION_ERROR)
                return
            self._commit(mt, merged)
        self._complete(ch, src, mt)

    def _store(self, mt: int, item: MissionItem) -> None:
        plan = self.plans[mt]
        if item.seq < len(plan):
            plan[item.seq] = item
        else:
            plan.append(replace(item, seq=len(plan)))

    def _complete(self, ch: Channel, src: tuple[int, int], mt: int) -> None:
        self._on_change(mt)
        if mt == MISSION:
            self._say(INFO, "Flight plan received")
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
            self._set_upload(None)
            log.info("mission upload from %s timed out", up.source)
            if not up.atomic:
                self._on_change(up.mission_type)
            self._say(WARNING, "Mission upload timeout")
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
            past_end = mavlink.MAV_MISSION_ERROR if mt == MISSION else None
            self._ack(ch, src, mt, past_end or mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        current = mt == MISSION and self._running() and msg.seq == self._current_seq()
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
