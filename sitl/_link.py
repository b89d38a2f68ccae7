"""UDP endpoints and MAVLink channels.

An :class:`Endpoint` is one bound UDP socket. It remembers who sent to it (its peers) and may
have fixed outputs (``--out``); everything it transmits goes to all of them. A
:class:`Channel` is one vehicle's end of a link: its own MAVLink codec (sequence numbers,
signing), the link's fault injector, and the endpoint it talks through. Several channels may
share one endpoint (the shared GCS port), each vehicle with its own codec.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import socket
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._errors import SitlError
from sitl._faults import FaultInjector, LinkFaults
from sitl._radio import Radio

Addr = tuple[str, int]
Scheduler = Callable[[float, Callable[[], None]], None]
Deliver = Callable[[object, "Channel", bytes], None]

log = logging.getLogger("sitl.link")

MAX_PEERS = 16
SIGNING_EPOCH = 1_420_070_400  # 2015-01-01, the MAVLink 2 signing time base


def split_frames(data: bytes) -> list[bytes]:
    """Cut a datagram into MAVLink 1/2 frames by their headers (no CRC check here)."""
    frames: list[bytes] = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic == 0xFD and i + 10 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        elif magic == 0xFE and i + 6 <= n:
            size = 8 + data[i + 1]
        else:
            i += 1
            continue
        if i + size > n:
            break
        frames.append(data[i : i + size])
        i += size
    return frames


class Endpoint:
    """A non-blocking UDP socket bound on ``host:port`` (0 = any free port)."""

    def __init__(self, host: str, port: int, name: str) -> None:
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise SitlError(f"cannot bind UDP {host}:{port} for {name}: {exc.strerror}") from None
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.peers: OrderedDict[Addr, None] = OrderedDict()
        self.outs: list[Addr] = []
        self.on_datagram: Callable[[bytes, Addr], None] | None = None
        self.sent = 0
        self.send_drops = 0

    def note_peer(self, addr: Addr) -> None:
        peers = self.peers
        if addr in peers:
            peers.move_to_end(addr)
            return
        if addr in self.outs:
            return  # a fixed output answering us: already served
        peers[addr] = None
        if len(peers) > MAX_PEERS:
            peers.popitem(last=False)

    @property
    def has_destinations(self) -> bool:
        return bool(self.peers) or bool(self.outs)

    def transmit(self, data: bytes) -> None:
        """Send ``data`` to every peer and every fixed output."""
        sendto = self.sock.sendto
        for dest in (*self.peers, *self.outs) if self.outs else self.peers:
            try:
                sendto(data, dest)
                self.sent += 1
            except (BlockingIOError, ConnectionRefusedError, OSError):
                self.send_drops += 1

    def read_ready(self, budget: int = 256) -> None:
        """Drain up to ``budget`` datagrams and hand each to :attr:`on_datagram`."""
        recv = self.sock.recvfrom
        handler = self.on_datagram
        for _ in range(budget):
            try:
                data, addr = recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except (ConnectionRefusedError, OSError):
                continue
            if handler is not None:
                handler(data, addr)

    def close(self) -> None:
        self.sock.close()


def _reject_unsigned(_mav: object, _msg_id: int) -> bool:
    return False


NEW_STREAM_WINDOW = 6_000_000  # a minute in signing units: how old a new stream may start


def _verified(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """ArduPilot's order: the signature first, then the stream's timestamp. pymavlink records
    a stream's timestamp before it checks the signature, so one forged frame with a far-future
    timestamp would lock the real sender of that stream out of the vehicle for good.
    Twin of ``firmware_rules/_signing.py`` ``_verified`` (sitl imports none of our packages):
    change both together."""
    signing = mav.signing
    digest = hashlib.sha256(bytes(signing.secret_key) + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    stamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    stream = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None and stamp <= last:
        return False  # a replay
    if last is None and stamp + NEW_STREAM_WINDOW < signing.timestamp:
        return False  # a new stream more than a minute in the past
    signing.stream_timestamps[stream] = stamp
    signing.timestamp = max(int(signing.timestamp), stamp)
    return True


class Channel:
    """One vehicle's end of one link: codec, faults, and the endpoint it uses."""

    def __init__(
        self,
        *,
        name: str,
        endpoint: Endpoint,
        sysid: int,
        compid: int,
        link_id: int,
        signing_key: bytes | None,
        schedule: Scheduler,
        seed: int,
    ) -> None:
        self.name = name
        self.endpoint = endpoint
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            sig = self.mav.signing
            sig.secret_key = signing_key
            sig.sign_outgoing = True
            sig.link_id = link_id
            sig.allow_unsigned_callback = _reject_unsigned
            sig.timestamp = int((time.time() - SIGNING_EPOCH) * 100_000)
            mav = self.mav
            mav.check_signature = lambda buf, s, c: _verified(mav, buf, s, c)
        self.signed = signing_key is not None
        self.faults = LinkFaults()
        self.injector = FaultInjector(self.faults, seed)
        self._schedule = schedule
        self.deliver: Deliver | None = None
        self.stream_row = -1  #: this link's row in :class:`sitl._streams.Streams`
        self.radio: Radio | None = None  #: the radio this link's bytes cross (GCS links)
        self.rx_messages = 0
        self.rx_errors = 0

    @property
    def has_destinations(self) -> bool:
        return self.endpoint.has_destinations

    # --------------------------------------------------------------------------- out
    def encode(self, msg: mavlink.MAVLink_message) -> bytes:
        mav = self.mav
        if self.signed:  # the timestamp follows the wall clock (never back), as ArduPilot's
            sig = mav.signing  # does: a ground station started later must accept our stream
            sig.timestamp = max(int(sig.timestamp), int((time.time() - SIGNING_EPOCH) * 100_000))
        buf: bytes = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def send(self, msg: mavlink.MAVLink_message) -> None:
        if self.endpoint.has_destinations:
            self.transmit(self.encode(msg))

    def transmit(self, data: bytes) -> None:
        """Send already-encoded bytes through the link's faults and its radio."""
        air = self.endpoint.transmit if self.radio is None else self._on_air
        if not self.faults.active:
            air(data)
            return
        for delay, out in self.injector.apply(data):
            if delay > 0:
                self._schedule(delay, lambda out=out: air(out))  # type: ignore[misc]
            else:
                air(out)

    def _on_air(self, data: bytes) -> None:
        assert self.radio is not None
        self.radio.carry(data, self.endpoint.transmit)

    # ---------------------------------------------------------------------------- in
    def receive(self, data: bytes) -> None:
        """A datagram (or one demultiplexed frame) arrived for this vehicle on this link."""
        if not self.faults.active:
            self._process(data)
            return
        for delay, out in self.injector.apply(data):
            if delay > 0:
                self._schedule(delay, lambda out=out: self._process(out))  # type: ignore[misc]
            else:
                self._process(out)

    def _process(self, data: bytes) -> None:
        deliver = self.deliver
        for frame in split_frames(data):
            try:
                msg = self.mav.decode(bytearray(frame))
            except Exception:  # pymavlink raises MAVError, struct.error, ValueError...
                self.rx_errors += 1
                continue
            if self.signed and isinstance(msg, mavlink.MAVLink_unknown):
                self.rx_errors += 1  # pymavlink skips the signature check for unknown ids
                continue
            self.rx_messages += 1
            if deliver is not None:
                try:
                    deliver(msg, self, frame)
                except Exception:
                    log.exception("%s: handling %s failed", self.endpoint.name, msg.get_type())
