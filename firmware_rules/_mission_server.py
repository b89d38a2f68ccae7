"""The mission protocol server of compid 191: how the OCU uploads and reads back the table.

Only ``MAV_MISSION_TYPE_MISSION`` is served (fence and rally plans get
``MAV_MISSION_UNSUPPORTED``), and only messages addressed to component 191 explicitly.

Upload (OCU -> agent)::

    MISSION_COUNT(count)  ->  MISSION_REQUEST_INT(0) ... MISSION_REQUEST_INT(count-1)
    MISSION_ITEM_INT(seq) ->  (next request) ... MISSION_ACK(result)

- An item that is not answered within 250 ms is requested again; after 5 unanswered requests
  (1.5 s) the upload ends with ``MAV_MISSION_OPERATION_CANCELLED``.
- A duplicate of an earlier item is ignored and the expected one re-requested; an item ahead
  of the expected one gets ``MAV_MISSION_INVALID_SEQUENCE`` (the upload goes on). Items from
  anyone but the uploader of the current transfer are ignored.
- Two *different* items for one seq within an upload mean items of two transfers met (a stale
  item of an earlier, abandoned upload taken for the requested one, or arriving after it):
  the upload ends with ``MAV_MISSION_ERROR`` and a warning, and the table in force stays.
- A bad item ends the upload with its code (``check_item``): ``MAV_MISSION_UNSUPPORTED``
  (not NAV_WAYPOINT), ``MAV_MISSION_UNSUPPORTED_FRAME``, ``MAV_MISSION_INVALID_PARAM5_X`` /
  ``6_Y`` / ``7``. ``count`` above the capacity gets ``MAV_MISSION_NO_SPACE``; a second
  uploader while one is active gets ``MAV_MISSION_DENIED``; a complete table that does not fit
  the drone's layout (when SWARM_K/N/ID are set) gets ``MAV_MISSION_INVALID``.
- A complete, valid table is stored at once (``MAV_MISSION_ACCEPTED``); the agent flies it from
  its next leg boundary. The last item repeated after the final ACK gets that ACK again; a
  *different* last item gets no ACK but a warning that the stored table may mix two uploads.
- Every MISSION_COUNT (and MISSION_CLEAR_ALL, and an upload timing out) starts clean: the final
  ACK of an earlier upload is never repeated after it.
- ``count = 0`` or MISSION_CLEAR_ALL clears the table, refused (``MAV_MISSION_DENIED``) in flight.

What cannot be told apart without a transfer id: a stale item of an earlier upload that
arrives for the requested seq while the current uploader's own answer is lost (or, for the last
item, arrives later than the ACK), and a delayed duplicate MISSION_COUNT (it restarts the
upload, as a deliberate restart does). The OCU's read-back (and ``TABLE_CRC`` in the report)
is what catches those.

Read-back (OCU -> agent): MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT(seq) ->
MISSION_ITEM_INT (MISSION_REQUEST -> MISSION_ITEM with float lat/lon); a seq past the end
gets ``MAV_MISSION_INVALID_SEQUENCE``. Read-back always returns the last accepted table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._table import MAX_ITEMS, Item, Table, check_item

M = mavlink
MISSION = M.MAV_MISSION_TYPE_MISSION
ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5

Send = Callable[[mavlink.MAVLink_message], None]
#: final check of a complete table: None if fine, else (MAV_MISSION_RESULT, reason)
CheckTable = Callable[[Table], "tuple[int, str] | None"]


@dataclass(slots=True)
class _Upload:
    src: tuple[int, int]
    count: int
    items: list[Item] = field(default_factory=list)
    asked_at: float = 0.0
    retries: int = 0


def _item(msg: mavlink.MAVLink_message) -> Item:
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        x, y = round(x * 1e7), round(y * 1e7)
    return Item(
        seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command), x=int(x), y=int(y),
        z=float(msg.z), param1=float(msg.param1), param2=float(msg.param2),
        param3=float(msg.param3), param4=float(msg.param4), autocontinue=int(msg.autocontinue),
    )  # fmt: skip


class MissionServer:
    """Serves the table. ``on_table`` receives each accepted table (or None when cleared)."""

    def __init__(
        self,
        *,
        send: Send,
        on_table: Callable[[Table | None], None],
        check_table: CheckTable,
        may_clear: Callable[[], bool],
        notify: Callable[[int, str], None],
        max_items: int = MAX_ITEMS,
        item_timeout: float = ITEM_TIMEOUT_S,
        retries: int = MAX_RETRIES,
    ) -> None:
        self._send = send
        self._on_table = on_table
        self._check = check_table
        self._may_clear = may_clear
        self._notify = notify
        self.max_items = max_items
        self.item_timeout = item_timeout
        self.retries = retries
        self.stored: Table | None = None
        self._up: _Upload | None = None
        #: the end of the last upload: its uploader, the item that ended it, the final result
        self._last_done: tuple[tuple[int, int], Item, int] | None = None

    @property
    def receiving(self) -> bool:
        return self._up is not None

    # ---------------------------------------------------------------------------- in
    def handle(self, msg: mavlink.MAVLink_message, now: float) -> bool:
        """Handle a mission message addressed to us; False if it is not one."""
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is None:
            return False
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "mission_type", MISSION) != MISSION:
            if kind != "MISSION_ACK":
                self._ack(src, M.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return True
        handler(self, msg, src, now)
        return True

    def _count(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now: float) -> None:
        up = self._up
        if up is not None and up.src != src:
            self._ack(src, M.MAV_MISSION_DENIED)
            return
        self._up, self._last_done = None, None
        count = int(msg.count)
        if count == 0:
            self._clear(src)
            return
        if count > self.max_items:
            self._ack(src, M.MAV_MISSION_NO_SPACE)
            return
        self._up = _Upload(src=src, count=count)
        self._request(now)

    def _item_in(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now: float) -> None:
        up = self._up
        seq = int(msg.seq)
        if up is None or up.src != src:
            self._late_item(_item(msg), src)
            return
        expected = len(up.items)
        if seq < expected:
            if _item(msg) != up.items[seq]:
                self._mixed(up, seq)
                return
            self._request(now)  # a duplicate: ask again for the one we want
            return
        if seq > expected:
            self._ack(src, M.MAV_MISSION_INVALID_SEQUENCE)
            self._request(now)
            return
        item = _item(msg)
        result = check_item(item)
        if result != M.MAV_MISSION_ACCEPTED:
            self._up = None
            self._notify(M.MAV_SEVERITY_WARNING, f"table item {seq} refused (result {result})")
            self._finish(src, item, result)
            return
        up.items.append(item)
        if len(up.items) < up.count:
            self._request(now)
            return
        self._complete(up, item)

    def _complete(self, up: _Upload, last: Item) -> None:
        self._up = None
        table = Table(tuple(up.items))
        verdict = self._check(table)
        if verdict is not None:
            self._notify(M.MAV_SEVERITY_WARNING, f"table refused: {verdict[1]}")
            self._finish(up.src, last, verdict[0])
            return
        self.stored = table
        self._on_table(table)
        self._finish(up.src, last, M.MAV_MISSION_ACCEPTED)

    def _mixed(self, up: _Upload, seq: int) -> None:
        """Two different items ``seq`` in one upload: items of two transfers met."""
        self._up, self._last_done = None, None
        self._notify(M.MAV_SEVERITY_WARNING, f"mixed uploads: refused at item {seq}")
        self._ack(up.src, M.MAV_MISSION_ERROR)

    def _late_item(self, item: Item, src: tuple[int, int]) -> None:
        """An item outside any upload of ``src``: only the one that ended its last upload."""
        done = self._last_done
        if done is None or done[0] != src or done[1].seq != item.seq:
            return
        if item == done[1]:
            self._ack(src, done[2])  # our final ACK was lost: say it again
            return
        # a different copy of the item that completed the upload: one of them was stale
        self._notify(M.MAV_SEVERITY_WARNING, f"item {item.seq} differs: table may be mixed")

    def _request_list(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now: float) -> None:
        count = len(self.stored) if self.stored else 0
        self._send(M.MAVLink_mission_count_message(src[0], src[1], count, MISSION))

    def _request_item(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now: float) -> None:
        seq = int(msg.seq)
        table = self.stored
        if table is None or not 0 <= seq < len(table):
            self._ack(src, M.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = table.items[seq]
        if msg.get_type() == "MISSION_REQUEST":
            x: float = it.x * 1e-7
            y: float = it.y * 1e-7
            cls = M.MAVLink_mission_item_message
        else:
            x, y = it.x, it.y
            cls = M.MAVLink_mission_item_int_message
        reply = cls(
            src[0], src[1], it.seq, it.frame, it.command, 0, it.autocontinue,
            it.param1, it.param2, it.param3, it.param4, x, y, it.z, MISSION,
        )  # fmt: skip
        self._send(reply)

    def _clear_all(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now: float) -> None:
        self._last_done = None
        self._clear(src)

    def _ack_in(self, msg: mavlink.MAVLink_message, src: tuple[int, int], now: float) -> None:
        pass  # the end of a read-back; nothing to do

    # ---------------------------------------------------------------------- timers
    def tick(self, now: float) -> None:
        up = self._up
        if up is None or now - up.asked_at < self.item_timeout:
            return
        if up.retries >= self.retries:
            self._up, self._last_done = None, None
            self._notify(M.MAV_SEVERITY_WARNING, f"table upload timed out at item {len(up.items)}")
            self._ack(up.src, M.MAV_MISSION_OPERATION_CANCELLED)
            return
        up.retries += 1
        self._ask(up, now)

    # --------------------------------------------------------------------- helpers
    def _request(self, now: float) -> None:
        up = self._up
        assert up is not None
        up.retries = 0
        self._ask(up, now)

    def _ask(self, up: _Upload, now: float) -> None:
        up.asked_at = now
        self._send(
            M.MAVLink_mission_request_int_message(up.src[0], up.src[1], len(up.items), MISSION)
        )

    def _clear(self, src: tuple[int, int]) -> None:
        if not self._may_clear():
            self._notify(M.MAV_SEVERITY_WARNING, "table cannot be cleared in flight")
            self._ack(src, M.MAV_MISSION_DENIED)
            return
        self.stored = None
        self._on_table(None)
        self._ack(src, M.MAV_MISSION_ACCEPTED)

    def _finish(self, src: tuple[int, int], last: Item, result: int) -> None:
        self._last_done = (src, last, result)
        self._ack(src, result)

    def _ack(self, src: tuple[int, int], result: int, mission_type: int = MISSION) -> None:
        self._send(M.MAVLink_mission_ack_message(src[0], src[1], result, mission_type))


_Handler = Callable[[MissionServer, mavlink.MAVLink_message, tuple[int, int], float], None]
_HANDLERS: dict[str, _Handler] = {
    "MISSION_COUNT": MissionServer._count,
    "MISSION_ITEM_INT": MissionServer._item_in,
    "MISSION_ITEM": MissionServer._item_in,
    "MISSION_REQUEST_LIST": MissionServer._request_list,
    "MISSION_REQUEST_INT": MissionServer._request_item,
    "MISSION_REQUEST": MissionServer._request_item,
    "MISSION_CLEAR_ALL": MissionServer._clear_all,
    "MISSION_ACK": MissionServer._ack_in,
}
