"""Endpoints: where MAVLink bytes come in and go out.

A UDP endpoint serves many vehicles: it remembers, per system id, the address that system last
sent from, and sends a vehicle's messages there (pymavlink's ``udpin`` replies only to the last
sender, which is wrong for a swarm on one port). ``udpin:H:P`` binds and answers whoever
talks; ``udpout:H:P`` sends to a fixed peer. ``memory:NAME`` is a link without a socket, for tests
and tools (like httpx's MockTransport): what the endpoint sends goes to the function given to
:meth:`Endpoint.attach`, and bytes handed to :meth:`Endpoint.receive` arrive as if heard, on the
endpoint's own thread. Other schemes (``tcp:``, serial devices) go through pymavlink's own
connections. Each endpoint has its own MAVLink state (sequence numbers,
signing) and may write every packet to a tlog.

Mission requests of an upload in progress are answered on the receiving thread from the bytes,
before any pymavlink object is built (:meth:`Endpoint.answer`): the frame's CRC and, on a
signed link, its signature are checked first, the answer is a frame packed once
(:class:`~ocu.link.frames.Packed`), and the request is then decoded and delivered like any
other message (listeners, waiters, the tlog). After each answer a socket endpoint reads
without sleeping for up to :data:`SPIN_S`: the next request comes within a fraction of a
millisecond, and waking a sleeping thread costs about as long as answering it. The spin gives
way (and the next answers skip it) when nothing comes in time or anything else wants the CPU
or the GIL meanwhile.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import advance_signing
from ocu.errors import ConfigError
from ocu.link.address import parse_link
from ocu.link.decode import Decoder
from ocu.link.frames import MAGIC_V2, SIGNED, Packed, frame_crc, sign, split
from ocu.link.signing import Signing
from ocu.link.tlog import TlogWriter

log = logging.getLogger("ocu.link")

Message = Any  # pymavlink MAVLink_message (untyped library)
Handler = Callable[[Message, "Endpoint"], None]
#: answers a mission request (its ``seq``) of an upload: the frame to send, or None to leave it
#: to the message's ordinary delivery
Answer = Callable[[int], Packed | None]
Sent = Callable[[int], None]  #: told the size of each answer sent

#: the requests :meth:`Endpoint.answer` takes: message id -> CRC_EXTRA (same payload layout:
#: seq uint16, target system, target component, mission type)
_REQUESTS = {
    cls.id: cls.crc_extra
    for cls in (
        mavlink.MAVLink_mission_request_int_message,
        mavlink.MAVLink_mission_request_message,
    )
}
_SIGNATURE = 13
#: seconds a socket endpoint keeps reading without sleeping after it answered a request (0:
#: never). On an idle machine waking a sleeping thread costs more than answering (~50 µs a
#: side on a 2-core VM): 501 items to the stand-in took ~60 ms with it, ~100 ms without
SPIN_S = 0.001
#: a pause this long inside the spin means another thread (the GIL) or process (the CPU) was
#: let run: unless that was the other end and its datagram is here, the spin gives way, as it
#: does when nothing came within SPIN_S (a slow link)
SPIN_PREEMPTED_S = 0.0002
#: answers sent without spinning after a spin that gave way, doubling while it keeps giving way
#: (up to SPIN_BACKOFF_MAX), back to SPIN_BACKOFF after SPIN_STREAK spins that did not
SPIN_BACKOFF = 16
SPIN_BACKOFF_MAX = 4096
SPIN_STREAK = 64
#: set on a request the endpoint answered itself (see :func:`answered`)
_ANSWERED = "_ocu_answered"


def answered(msg: Message) -> bool:
    """Was this mission request already answered by the endpoint it came in on?"""
    return bool(getattr(msg, _ANSWERED, False))


def new_mavlink(source_system: int, source_component: int) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    return mav


def _reset_parser(mav: Any) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


class Endpoint:
    """One MAVLink transport. Call :meth:`start`; messages go to ``handler``."""

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        handler: Handler,
        tlog: TlogWriter | None = None,
    ) -> None:
        self.url = url
        url, self.id_offset = parse_link(url)  #: added to system ids: airframe ids (address.py)
        self.mav = new_mavlink(source_system, source_component)
        self._decoder = Decoder(self.mav)  # whole frames, fast (pymavlink's objects)
        self._handler = handler
        self._tlog = tlog
        self._lock = threading.Lock()
        self._signing = False
        self._peers: dict[int, tuple[str, int]] = {}
        self._fixed: tuple[str, int] | None = None
        self._sock: socket.socket | None = None
        self._conn: Any = None
        self._inbox: queue.Queue[bytes] | None = None  #: memory: bytes to deliver
        self._peer: Callable[[bytes], None] | None = None  #: memory: where sends go
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        #: (wire system id, component, mission type) -> the upload answering its requests;
        #: replaced whole, never changed in place (the receiving thread reads it unlocked)
        self._answers: dict[tuple[int, int, int], tuple[Answer, Sent | None]] = {}
        self._spin_until = 0.0  #: perf_counter time to read without sleeping until
        self._spin_skip = 0  #: answers still to send without spinning (SPIN_BACKOFF)
        self._spin_backoff = SPIN_BACKOFF  #: what the next spin that gives way skips
        self._spin_streak = 0  #: spins in a row that heard their datagram in time
        self._nb: socket.socket | None = None  #: the socket again, without a timeout
        self._rxbuf = bytearray()  #: what the spin reads into (sockets: 64 KiB)
        self.rx_packets = 0
        self.rx_bad = 0
        self.rx_unsigned = 0  #: unsigned frames a signed link let through the parser, dropped
        scheme, _, rest = url.partition(":")
        if scheme == "memory":
            self._inbox = queue.Queue()
        elif scheme in ("udpin", "udp", "udpout"):
            host, _, port = rest.rpartition(":")
            try:
                addr = (host or "127.0.0.1", int(port))
            except ValueError:
                raise ConfigError(f"{url!r}: the port must be a number") from None
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            if scheme == "udpout":
                self._fixed = addr
                self._sock.bind(("127.0.0.1" if addr[0].startswith("127.") else "", 0))
            else:
                try:
                    self._sock.bind(addr)
                except OSError as exc:
                    raise ConfigError(f"cannot listen on {url}: {exc}") from None
            # (a non-blocking socket read until empty ingests 25 % faster, but its threads then
            # keep the GIL from the API: REST p99 went from 37-86 ms to 0.14-3.1 s with 1000
            # drones, bench/README.md; the poll this timeout makes per read is the API's turn)
            self._sock.settimeout(0.2)
            self._nb = self._sock.dup()  # the same socket: reads that never wait (spinning)
            self._nb.settimeout(0.0)
            self._rxbuf = bytearray(65535)
        else:
            try:
                self._conn = mavutil.mavlink_connection(
                    url,
                    source_system=source_system,
                    source_component=source_component,
                    dialect="ardupilotmega",
                    autoreconnect=True,
                )
            except Exception as exc:  # pymavlink raises bare exceptions for bad devices
                raise ConfigError(f"cannot open {url}: {exc}") from None
            # our own MAVLink 2 codec: pymavlink opens tcp: and serial links with a MAVLink 1
            # one unless MAVLINK20 is set in the environment, which must never matter here
            self.mav.file = self._conn

    def setup_signing(self, signing: Signing, *, link_id: int) -> None:
        """Sign everything sent; accept only correctly signed messages (see
        :class:`~ocu.link.signing.Signing`; its timestamp must never go back: the service
        persists the last one it used). An unsigned ``signing`` changes nothing."""
        signing.apply(self.mav, link_id=link_id)
        self._signing = self._signing or signing.enabled

    @property
    def signed(self) -> bool:
        """True when only correctly signed input is taken (see :meth:`setup_signing`)."""
        return self._signing

    @property
    def signing_timestamp(self) -> int:
        return int(self.mav.signing.timestamp or 0)

    @property
    def local_port(self) -> int | None:
        return self._sock.getsockname()[1] if self._sock is not None else None

    @property
    def peer_count(self) -> int:
        """How many addresses a send to every peer goes to (1 for a fixed or non-UDP peer)."""
        return max(1, len(set(self._peers.values()))) if self._fixed is None else 1

    def knows(self, sysid: int) -> bool:
        return (
            sysid in self._peers
            or self._fixed is not None
            or self._conn is not None
            or self._peer is not None
        )

    def attach(self, peer: Callable[[bytes], None]) -> None:
        """``memory:`` only: every frame this endpoint sends is handed to ``peer``."""
        if self._inbox is None:
            raise ConfigError(f"{self.url}: only a memory: endpoint takes a peer function")
        self._peer = peer

    def receive(self, data: bytes) -> None:
        """``memory:`` only: ``data`` (whole frames) arrives as if heard on the link."""
        if self._inbox is None:
            raise ConfigError(f"{self.url}: only a memory: endpoint receives by hand")
        self._inbox.put(data)

    def answer(
        self, sysid: int, compid: int, mission_type: int, fn: Answer, sent: Sent | None = None
    ) -> None:
        """Answer the MISSION_REQUEST_INT / MISSION_REQUEST of (``sysid`` as on the wire,
        ``compid``) for ``mission_type`` with what ``fn`` gives, the moment the request is
        verified; ``sent`` is told the size of every answer that went out."""
        with self._lock:
            self._answers = {**self._answers, (sysid, compid, mission_type): (fn, sent)}

    def stop_answering(self, sysid: int, compid: int, mission_type: int, fn: Answer) -> None:
        """Undo :meth:`answer` (if ``fn`` is still the one answering)."""
        key = (sysid, compid, mission_type)
        with self._lock:
            got = self._answers.get(key)
            if got is not None and got[0] is fn:
                self._answers = {k: v for k, v in self._answers.items() if k != key}

    def start(self) -> Endpoint:
        self._thread = threading.Thread(target=self._run, name=f"mav {self.url}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._sock is not None:
            self._sock.close()
        if self._nb is not None:
            self._nb.close()
        if self._conn is not None:
            self._conn.close()

    # -- receive -----------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                if self._inbox is not None:
                    with contextlib.suppress(queue.Empty):
                        self.feed(self._inbox.get(timeout=0.2), None)
                elif self._sock is not None:
                    if self._spin_until:
                        got = self._spin()
                        if got is not None:
                            self.feed(*got)
                        continue
                    try:
                        data, addr = self._sock.recvfrom(65535)
                    except TimeoutError:
                        continue
                    self.feed(data, addr)
                else:
                    data = self._conn.recv(4096)  # a byte stream: a frame may span two reads
                    if not data:
                        self._stop.wait(0.005)
                        continue
                    msgs = self.mav.parse_buffer(bytes(data))
                    if msgs:
                        self._deliver(msgs, None)
            except OSError:
                if self._stop.is_set():
                    return
                self._stop.wait(0.1)
            except Exception:  # one bad packet must never stop the link
                log.exception("error handling MAVLink input on %s", self.url)

    def _spin(self) -> tuple[bytes, tuple[str, int]] | None:
        """Read without sleeping until a datagram comes (it is returned) or the spin gives way:
        :attr:`_spin_until` passed, or the spin was paused (SPIN_PREEMPTED_S) -- then None,
        and the next answers go out without spinning (SPIN_BACKOFF)."""
        assert self._nb is not None
        recv, buf, deadline = self._nb.recvfrom_into, self._rxbuf, self._spin_until
        clock, pause = time.perf_counter, os.sched_yield
        self._spin_until = 0.0
        last = clock()
        paused = False
        while True:
            try:
                n, addr = recv(buf)
            except BlockingIOError:
                now = clock()
                if paused or now >= deadline:
                    self._spin_skip = self._spin_backoff
                    self._spin_backoff = min(2 * self._spin_backoff, SPIN_BACKOFF_MAX)
                    self._spin_streak = 0
                    return None
                # paused: something else ran here meanwhile. The other end, woken on this
                # CPU, has sent its datagram by now (read once more); anyone else needs the CPU
                paused = now - last > SPIN_PREEMPTED_S
                last = now
                if not paused:
                    pause()  # a task waiting for this CPU (the other end?) runs first
                continue
            self._spin_streak += 1
            if self._spin_streak >= SPIN_STREAK:
                self._spin_backoff = SPIN_BACKOFF
            return bytes(memoryview(buf)[:n]), addr

    def feed(self, data: bytes, addr: tuple[str, int] | None) -> None:
        """Parse one datagram and deliver its messages (also the ingest benchmark's entry).

        A datagram holds whole frames: what a truncated earlier one left in the parser is
        dropped (counted bad), or it would swallow the start of this one's first frame.
        """
        if self.mav.buf_len():
            self.rx_bad += 1
            _reset_parser(self.mav)
        frames = split(data)
        if frames is not None:
            answers = self._answers
            msgs: list[Message] = []
            for frame in frames:
                if answers and frame[0] == MAGIC_V2 and frame[7] in _REQUESTS:
                    how = self._answerer(frame, answers)
                    if how is not None:  # verified: answered now, then delivered as usual
                        self._deliver(msgs, addr)
                        msgs = []
                        self._answer_now(frame, *how, addr)
                        continue
                try:
                    msgs.append(self._decoder.decode(frame))
                except mavlink.MAVError:
                    self.rx_bad += 1  # a bad CRC or signature: parse_buffer's BAD_DATA
            self._deliver(msgs, addr)
            return
        try:
            msgs = self.mav.parse_buffer(data)
        except Exception:
            self.rx_bad += 1
            return
        if msgs:
            self._deliver(msgs, addr)

    def _answerer(
        self, frame: bytearray, answers: dict[tuple[int, int, int], tuple[Answer, Sent | None]]
    ) -> tuple[Answer, Sent | None] | None:
        """The upload a mission request frame is for, if its CRC (and on a signed link its
        signature) is right; None leaves the frame to the ordinary path, which reports it."""
        if frame[8] or frame[9]:
            return None  # a message id above 255
        mlen, flags = frame[1], frame[2]
        mission_type = frame[14] if mlen >= 5 else 0  # trailing zeros trimmed
        how = answers.get((frame[5], frame[6], mission_type))
        if how is None:
            return None
        signing = self.mav.signing
        keyed = signing.secret_key is not None
        if flags != (SIGNED if keyed else 0):
            return None  # unsigned on a signed link (or the reverse): pymavlink's rules
        end = len(frame) - (_SIGNATURE if keyed else 0) - 2  # where the CRC field starts
        if frame_crc(frame, end, _REQUESTS[frame[7]]) != frame[end] | frame[end + 1] << 8:
            return None
        if keyed:
            if not self.mav.check_signature(frame, frame[5], frame[6]):
                return None  # (firmware_rules' check records a stream only when it passes)
            signing.sig_count += 1  # what MAVLink.decode counts for a good signature
            signing.goodsig_count += 1
        return how

    def _answer_now(
        self, frame: bytearray, fn: Answer, sent: Sent | None, addr: tuple[str, int] | None
    ) -> None:
        """A verified request: in the tlog, answered, then decoded and delivered."""
        sysid = frame[5]
        if addr is not None and self._peers.get(sysid) != addr:
            self._peers[sysid] = addr  # as delivery does: the answer goes where it came from
        if self._tlog is not None:
            self._tlog.write(bytes(frame))
        mlen = frame[1]
        seq = (frame[10] if mlen >= 1 else 0) | (frame[11] << 8 if mlen >= 2 else 0)
        packed = fn(seq)
        if packed is not None:
            buf = self._frame(packed)
            if self._transmit(buf, sysid):
                if self._nb is not None and SPIN_S > 0:
                    if self._spin_skip:
                        self._spin_skip -= 1
                    else:  # the next request is close
                        self._spin_until = time.perf_counter() + SPIN_S
                if sent is not None:
                    sent(len(buf))
        msg = self._decoder.decode(frame, verified=True)
        if packed is not None:
            setattr(msg, _ANSWERED, True)
        self.rx_packets += 1
        self._handler(msg, self)

    def _deliver(self, msgs: list[Message], addr: tuple[str, int] | None) -> None:
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.rx_bad += 1
                continue
            if self._signing and isinstance(msg, mavlink.MAVLink_unknown):
                self.rx_bad += 1  # pymavlink skips the signature check of unknown ids
                continue
            if self._signing and not msg.get_signed():
                # an unsigned RADIO_STATUS, which the parser lets through (a local radio
                # cannot sign): anyone can forge it, so it changes no route and no state (a
                # forged one carrying a flying drone's system id used to send that drone's
                # LAND NOW to the forger). Counted, never delivered, not in the tlog.
                self.rx_unsigned += 1
                continue
            self.rx_packets += 1
            sysid = msg.get_srcSystem()
            if addr is not None and self._peers.get(sysid) != addr:
                self._peers[sysid] = addr
            if self._tlog is not None:
                self._tlog.write(bytes(msg.get_msgbuf()))
            self._handler(msg, self)

    # -- send --------------------------------------------------------------------------------
    def send(self, msg: Message, sysid: int | None = None) -> bool:
        """Send to a system (its last address) or, with ``sysid`` None, to every known peer."""
        with self._lock:
            if self._signing:  # the timestamp follows the wall clock: a restarted peer, whose
                advance_signing(self.mav)  # window opens at its own clock, must accept us
            buf = msg.pack(self.mav)
        return self._transmit(buf, sysid)

    def send_packed(self, packed: Packed, sysid: int | None = None) -> bool:
        """:meth:`send` for a message packed once: the same bytes ``msg.pack`` would give."""
        return self._transmit(self._frame(packed), sysid)

    def _frame(self, packed: Packed) -> bytes:
        """``packed`` framed as this endpoint's ``msg.pack(self.mav)`` frames a message."""
        mav = self.mav
        with self._lock:
            signing = mav.signing
            if self._signing:
                advance_signing(mav)
            if not signing.sign_outgoing:
                return packed.frame(mav.seq, mav.srcSystem, mav.srcComponent, 0)
            core = packed.frame(mav.seq, mav.srcSystem, mav.srcComponent, SIGNED)
            buf = sign(core, signing.secret_key, signing.link_id, signing.timestamp)
            signing.timestamp += 1
            return buf

    def _transmit(self, buf: bytes, sysid: int | None) -> bool:
        if self._tlog is not None:
            self._tlog.write(bytes(buf))
        if self._conn is not None:
            self._conn.write(buf)
            return True
        if self._inbox is not None:
            if self._peer is not None:
                self._peer(bytes(buf))
            return self._peer is not None
        assert self._sock is not None
        if self._fixed is not None:
            targets = [self._fixed]
        elif sysid is None:
            targets = list(set(self._peers.values()))
        else:
            peer = self._peers.get(sysid)
            targets = [peer] if peer else []
        for t in targets:
            try:
                self._sock.sendto(buf, t)
            except OSError as exc:
                log.debug("send to %s failed: %s", t, exc)
        return bool(targets)
