"""The agent's one MAVLink connection: to its autopilot, through which it also meets the OCU.

pymavlink opens the transport from any connection string it knows (``udpout:HOST:PORT``,
``udpin:HOST:PORT``, ``tcp:HOST:PORT``, a serial device with ``baud``); this module keeps its
own MAVLink 2 codec (source component 191) so the process-wide MAVLink 1/2 switch of
``mavutil`` never matters, and parses whole reads with ``parse_buffer``. A TCP link that
drops is reconnected here, one quick attempt a second, never inside pymavlink's own
reconnect (which blocks for seconds on every send and read, so a SIGTERM went unheeded).
With a signing key (:mod:`firmware_rules._signing`) it signs all it sends and drops all it
cannot verify, counting those in :attr:`Link.refused`.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import time
from collections.abc import Iterable

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import _signing as signing
from firmware_rules._errors import LinkError

COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
RECONNECT_S = 1.0  #: seconds between two attempts to reopen a dropped TCP link
CONNECT_S = 0.5  #: longest one attempt may block the agent's loop
log = logging.getLogger("firmware_rules.link")


class Link:
    """A MAVLink 2 endpoint as system ``sysid`` (0 until the autopilot's is known), compid 191;
    signed with ``signing_key`` (32 bytes) if one is given."""

    def __init__(
        self, url: str, *, baud: int = 57600, sysid: int = 0, signing_key: bytes | None = None
    ) -> None:
        codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=COMPID)
        if signing_key is not None:
            signing.enable_signing(codec, signing_key)  # a bad key fails before any socket opens
        try:
            self._conn = mavutil.mavlink_connection(
                url, baud=baud, source_system=sysid, source_component=COMPID,
            )  # fmt: skip
        except Exception as exc:  # pymavlink raises OSError, SerialException, ValueError...
            raise LinkError(f"cannot open autopilot connection {url!r}: {exc}") from None
        self.url = url
        self._tcp = url.startswith("tcp:")
        if self._tcp:
            self._conn.retries = 0  # one connect per attempt (do_connect); we pace them
        self._down_at: float | None = None  #: when the TCP link dropped (None: it is up)
        self._tried_at = 0.0
        #: UDP delivers whole frames per datagram: a truncated one must not eat the next
        self._datagrams = url.split(":", 1)[0] in ("udp", "udpin", "udpout", "udpbcast")
        codec.file = self._conn
        codec.robust_parsing = True
        self.mav = codec
        self.signed = signing_key is not None
        self.sent = 0
        self.received = 0
        self.send_errors = 0
        self._unknown_refused = 0

    @property
    def refused(self) -> int:
        """Frames dropped for their signature: unsigned, forged, replayed, or of unknown id."""
        if not self.signed:
            return 0
        return int(self.mav.signing.reject_count) + self._unknown_refused

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @sysid.setter
    def sysid(self, value: int) -> None:
        self.mav.srcSystem = value

    def _dropped(self) -> None:
        if self._down_at is None:
            log.warning("autopilot link %s closed; reconnecting", self.url)
            self._down_at = time.monotonic()
        with contextlib.suppress(Exception):
            self._conn.port.close()

    def _reconnect(self) -> None:
        now = time.monotonic()
        if now - self._tried_at < RECONNECT_S:
            return
        self._tried_at = now
        try:  # our own connect, bounded: pymavlink's blocks without a timeout
            sock = socket.create_connection(self._conn.destination_addr, timeout=CONNECT_S)
        except OSError as exc:
            log.debug("reconnect to %s failed: %s", self.url, exc)
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._conn.port = sock
        self._conn.fd = sock.fileno()
        self._reset_parser()
        log.warning("autopilot link %s open again", self.url)
        self._down_at = None

    def send(self, msg: mavlink.MAVLink_message) -> None:
        if self._down_at is not None:
            self.send_errors += 1
            return
        if self.signed:
            signing.advance(self.mav)
        try:
            self.mav.send(msg)
            self.sent += 1
        except (OSError, ValueError) as exc:
            self.send_errors += 1
            log.debug("send failed: %s", exc)

    def poll(self, timeout: float) -> list[mavlink.MAVLink_message]:
        """Every message that arrives within ``timeout`` seconds (returns early on data)."""
        if self._down_at is not None:
            self._reconnect()
            if self._down_at is not None:
                time.sleep(timeout)
                return []
        fd = getattr(self._conn, "fd", None)
        if fd is not None:
            try:
                ready, _, _ = select.select([fd], [], [], timeout)
            except (OSError, ValueError):
                ready = []
            if not ready:
                return []
        out: list[mavlink.MAVLink_message] = []
        for i in range(64):
            try:
                data = self._conn.recv(65536)
            except OSError as exc:
                log.debug("receive failed: %s", exc)
                if self._tcp:
                    self._dropped()
                break
            if not data:
                if self._tcp and fd is not None and i == 0:
                    self._dropped()  # readable yet empty: the peer closed the connection
                break
            if self._datagrams and self.mav.buf_len():
                self._reset_parser()  # the rest of a truncated datagram: drop it
            try:
                msgs = self.mav.parse_buffer(bytes(data) if not isinstance(data, bytes) else data)
            except mavlink.MAVError as exc:
                log.debug("bad frame: %s", exc)
                continue
            out += self._accepted(msgs or ())
        self.received += len(out)
        return out

    def _accepted(self, msgs: Iterable[mavlink.MAVLink_message]) -> list[mavlink.MAVLink_message]:
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue  # (a refused signature is one too: counted by pymavlink)
            if self.signed and isinstance(m, mavlink.MAVLink_unknown):
                self._unknown_refused += 1  # pymavlink skips the signature check for these
                continue
            out.append(m)
        return out

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def close(self) -> None:
        with contextlib.suppress(Exception):  # a dead transport must not fail a shutdown
            self._conn.close()
