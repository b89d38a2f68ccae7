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
"""

from __future__ import annotations

import contextlib
import logging
import queue
import socket
import threading
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import advance_signing
from ocu.errors import ConfigError
from ocu.link.address import parse_link
from ocu.link.decode import Decoder
from ocu.link.frames import split
from ocu.link.signing import Signing
from ocu.link.tlog import TlogWriter

log = logging.getLogger("ocu.link")

Message = Any  # pymavlink MAVLink_message (untyped library)
Handler = Callable[[Message, "Endpoint"], None]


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
            msgs = []
            for frame in frames:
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
