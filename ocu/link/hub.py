"""The link hub: every endpoint of the OCU, routing by airframe id, waiters and heartbeats.

Messages from any endpoint reach every listener (the fleet state) and the waiters of the
protocol clients (a mission upload waits for MISSION_REQUEST_INT from one airframe and
component). Sends go to the endpoint the target airframe was last heard on. Everything above
the hub speaks airframe ids (:mod:`ocu.link.address`: a link's system id plus its id offset);
the hub translates them to and from the system ids on the wire.
"""

from __future__ import annotations

import copy
import queue
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.link.address import SYSTEM_IDS, check_offsets, link_options
from ocu.link.endpoint import Endpoint, Message
from ocu.link.load import LinkLoad
from ocu.link.signing import Signing
from ocu.link.tlog import TlogWriter

#: hears every message with the airframe id of its sender
Listener = Callable[[Message, int], None]

MAV_COMP_ID_MISSIONPLANNER = mavlink.MAV_COMP_ID_MISSIONPLANNER


@dataclass(eq=False)
class _Waiter:
    """Messages of one airframe (and component) and types: queued, or handed to ``callback`` on
    the receiving thread at once (protocol steps that must not wait for a thread switch)."""

    sysid: int
    compid: int | None
    types: frozenset[str]
    callback: Callable[[Message], None] | None = None
    q: queue.Queue[Message] = field(default_factory=queue.Queue)


class LinkHub:
    """All MAVLink endpoints of one OCU."""

    def __init__(
        self,
        urls: Iterable[str],
        *,
        sysid: int = 255,
        compid: int = MAV_COMP_ID_MISSIONPLANNER,
        tlog: Path | None = None,
        heartbeat_hz: float = 1.0,
        signing: Signing | None = None,
    ) -> None:
        """``signing``: every endpoint signs with it, link ids 0, 1, ... (None: unsigned)."""
        self.sysid = sysid
        self.compid = compid
        self._tlog = TlogWriter(tlog) if tlog else None
        self._listeners: list[Listener] = []
        self._waiters: dict[int, list[_Waiter]] = {}
        self._wlock = threading.Lock()
        urls = list(urls)
        check_offsets(urls)
        self._route: dict[int, Endpoint] = {}  #: airframe id -> where it was last heard
        self.endpoints = [
            Endpoint(
                u,
                source_system=sysid,
                source_component=compid,
                handler=self._on_message,
                tlog=self._tlog,
            )
            for u in urls
        ]
        if signing is not None:
            for link_id, ep in enumerate(self.endpoints):
                ep.setup_signing(signing, link_id=link_id)
        self._hb_period = 1.0 / heartbeat_hz
        self._stop = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self.mav = self.endpoints[0].mav  # a packer for building messages
        #: per endpoint: its radio's budget (bytes/s of autopilot time, ?budget=B) and load
        self.budgets: dict[Endpoint, float | None] = {
            ep: link_options(u)[2] for ep, u in zip(self.endpoints, urls, strict=True)
        }
        self.loads: dict[Endpoint, LinkLoad] = {ep: LinkLoad() for ep in self.endpoints}

    def start(self) -> LinkHub:
        for ep in self.endpoints:
            ep.start()
        self._hb_thread = threading.Thread(
            target=self._heartbeats, name="ocu heartbeat", daemon=True
        )
        self._hb_thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        for ep in self.endpoints:
            ep.close()
        if self._tlog is not None:
            self._tlog.close()

    def auth(self) -> dict[str, Any]:
        """Is every link signed; if not, the warning the operator must see."""
        unsigned = [ep.url for ep in self.endpoints if not ep.signed]
        warning = None
        if unsigned:
            warning = (
                f"MAVLink link {', '.join(unsigned)} is unauthenticated (no signing key): anyone "
                "who reaches it can command the drones and forge their positions, so alarms "
                "and figures here may be false; set [service] signing_key_file"
            )
        return {"signed": not unsigned, "warning": warning}

    def add_listener(self, fn: Listener) -> None:
        self._listeners.append(fn)

    # -- routing -----------------------------------------------------------------------------
    def _on_message(self, msg: Message, ep: Endpoint) -> None:
        self.loads[ep].heard(len(msg.get_msgbuf()))
        wire = msg.get_srcSystem()
        src = wire + ep.id_offset if wire else 0  # system 0 (an agent not yet told its id)
        if self._route.get(src) is not ep:
            self._route[src] = ep
        for fn in self._listeners:
            fn(msg, src)
        waiters = self._waiters.get(src)
        if waiters:
            mtype = msg.get_type()
            comp = msg.get_srcComponent()
            for w in list(waiters):
                if mtype in w.types and (w.compid is None or w.compid == comp):
                    if w.callback is not None:
                        w.callback(msg)
                    else:
                        w.q.put(msg)

    def systems(self) -> list[int]:
        """The airframe ids heard so far."""
        return sorted(self._route)

    def link_of(self, sysid: int) -> Endpoint | None:
        """The endpoint airframe ``sysid`` was last heard on (None: not heard yet)."""
        return self._route.get(sysid)

    def send(self, msg: Message, sysid: int | None = None) -> bool:
        """Send to one airframe id (on the link it was last heard on; not heard yet: on every
        link whose ids hold it), or with None to every endpoint. A ``target_system`` equal to
        the airframe id goes out as the link's system id."""
        if sysid is None:
            sent = False
            for ep in self.endpoints:
                if ep.send(msg, None):
                    sent = True
                    self.loads[ep].sent(len(msg.get_msgbuf()))
            return sent
        last = self._route.get(sysid)
        eps = [last] if last is not None else [
            e for e in self.endpoints if 0 < sysid - e.id_offset <= SYSTEM_IDS
        ]  # fmt: skip
        sent = False
        for e in eps:
            wire, out = sysid - e.id_offset, msg
            if wire != sysid and getattr(msg, "target_system", None) == sysid:
                out = copy.copy(msg)  # the caller's message may be sent again (a retry)
                out.target_system = wire
            if e.send(out, wire):
                sent = True
                self.loads[e].sent(len(out.get_msgbuf()))
        return sent

    def _heartbeats(self) -> None:
        while not self._stop.wait(self._hb_period):
            hb = self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
            for ep in self.endpoints:
                if ep.send(hb, None):
                    self.loads[ep].sent(len(hb.get_msgbuf()) * ep.peer_count)

    # -- waiting -----------------------------------------------------------------------------
    def waiter(
        self,
        sysid: int,
        compid: int | None,
        *types: str,
        callback: Callable[[Message], None] | None = None,
    ) -> _Waiter:
        w = _Waiter(sysid, compid, frozenset(types), callback)
        with self._wlock:
            self._waiters[sysid] = [*self._waiters.get(sysid, []), w]
        return w

    def drop(self, w: _Waiter) -> None:
        with self._wlock:
            rest = [x for x in self._waiters.get(w.sysid, []) if x is not w]
            if rest:
                self._waiters[w.sysid] = rest
            else:
                self._waiters.pop(w.sysid, None)

    @staticmethod
    def next(
        w: _Waiter, timeout: float, accept: Callable[[Message], bool] | None = None
    ) -> Message | None:
        """The next message of a waiter that ``accept`` takes, within ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                msg = w.q.get(timeout=left)
            except queue.Empty:
                return None
            if accept is None or accept(msg):
                return msg

    def encode(self, name: str, *args: Any) -> Message:
        """Build a message with this hub's packer, e.g. ``encode("mission_count", ...)``."""
        return getattr(self.mav, f"{name}_encode")(*args)
