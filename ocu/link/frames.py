"""Whole MAVLink frames in one datagram, decoded without the byte-stream parser.

A UDP datagram from an autopilot holds whole frames (ArduCopter sends one per datagram; the
stand-in may pack several). pymavlink's ``parse_buffer`` is a byte-stream state machine: it
copies the buffer per frame and calls itself once more per frame to learn there is no next
one, which is about 40 % of its cost per message. :func:`split` cuts a datagram at the frame
lengths its headers state; each frame then goes straight to ``MAVLink.decode``, which checks
the CRC and the signature exactly as ``parse_buffer`` would. A datagram that is not exactly
whole frames (a truncated or garbled one) gives None: the endpoint then takes the byte-stream
path, which reports the bad bytes as before.

The other way, :class:`Packed` is a message packed once and framed per send (what the mission
upload answers each request with), :func:`sign` its signature block, and :func:`crc16` /
:func:`frame_crc` MAVLink's checksum computed in C: pymavlink's ``x25crc`` is a Python loop
per byte unless ``fastcrc`` is installed, 10 µs for a mission item's frame.
"""

from __future__ import annotations

import binascii
import hashlib

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
SIGNED = 0x01  #: MAVLINK_IFLAG_SIGNED, the only incompatibility flag MAVLink 2 defines
_V2_OVERHEAD = 12  #: header 10 + CRC 2
_V1_OVERHEAD = 8  #: header 6 + CRC 2
_SIGNATURE = 13


def split(data: bytes) -> list[bytearray] | None:
    """The frames of ``data`` in order, or None unless it is whole frames and nothing else."""
    frames: list[bytearray] = []
    i, end = 0, len(data)
    while i < end:
        magic = data[i]
        if magic == MAGIC_V2:
            if i + 3 > end:
                return None
            flags = data[i + 2]
            if flags & ~SIGNED:
                return None  # an unknown incompatibility flag: the parser reports it
            size = _V2_OVERHEAD + data[i + 1] + (_SIGNATURE if flags & SIGNED else 0)
        elif magic == MAGIC_V1:
            if i + 2 > end:
                return None
            size = _V1_OVERHEAD + data[i + 1]
        else:
            return None
        if i + size > end:
            return None
        frames.append(bytearray(data) if size == end else bytearray(data[i : i + size]))
        i += size
    return frames


# -- checksum, signature and frames packed once ------------------------------------------------
#: each byte with its bits in reverse order: CRC-16/MCRF4XX (MAVLink's checksum, pymavlink's
#: ``x25crc``) is binascii's CRC-CCITT with every byte and the register reflected
_REVERSED = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_REVERSED_BYTE = [bytes((b,)) for b in _REVERSED]
_crc_ccitt = binascii.crc_hqx


def crc16(data: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """MAVLink's CRC of ``data`` going on from ``crc`` (``x25crc(data).crc`` for the default),
    in C: pymavlink's own falls back to a loop in Python per byte without ``fastcrc``."""
    start = _REVERSED[crc & 0xFF] << 8 | _REVERSED[crc >> 8]
    out = _crc_ccitt(data.translate(_REVERSED), start)
    return _REVERSED[out & 0xFF] << 8 | _REVERSED[out >> 8]


def frame_crc(frame: bytes | bytearray, end: int, crc_extra: int) -> int:
    """The checksum of a MAVLink frame whose CRC field starts at ``end``: over the bytes after
    the magic up to ``end``, then the message kind's CRC_EXTRA byte."""
    out = _crc_ccitt(frame[1:end].translate(_REVERSED), 0xFFFF)
    out = _crc_ccitt(_REVERSED_BYTE[crc_extra], out)
    return _REVERSED[out & 0xFF] << 8 | _REVERSED[out >> 8]


def sign(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes:
    """``frame`` (flagged signed, with its CRC) and its signature block, as pymavlink's
    ``sign_packet`` appends it: link id, 48-bit timestamp, the first 6 bytes of
    SHA-256(key + everything before them)."""
    body = frame + _LINK[link_id] + (timestamp & 0xFFFF_FFFF_FFFF).to_bytes(6, "little")
    return body + hashlib.sha256(key + body).digest()[:6]


_LINK = [bytes((i,)) for i in range(256)]


class Packed:
    """One outgoing message packed once (its payload trimmed of trailing zeros, as MAVLink 2
    sends it); per send only the header (sequence number, sender, signed flag), the CRC and the
    signature are new. :meth:`frame` gives the bytes pymavlink's ``msg.pack(mav)`` gives."""

    __slots__ = ("_last", "crc_extra", "msgid", "payload")

    def __init__(self, msgid: int, crc_extra: int, payload: bytes) -> None:
        self.msgid = msgid
        self.crc_extra = crc_extra
        self.payload = payload.rstrip(b"\x00") or payload[:1]  # pymavlink keeps one byte
        #: the last frame made and what it was made for: one tuple, so a reader on another
        #: thread never pairs one frame with another's key
        self._last: tuple[tuple[int, int, int, int], bytes] | None = None

    def frame(self, seq: int, src_system: int, src_component: int, incompat: int) -> bytes:
        """Header, payload and CRC (no signature block: see :func:`sign`)."""
        key = (seq, src_system, src_component, incompat)
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        m, payload = self.msgid, self.payload
        head = bytes(
            (MAGIC_V2, len(payload), incompat, 0, seq, src_system, src_component,
             m & 0xFF, m >> 8 & 0xFF, m >> 16)
        )  # fmt: skip
        body = head + payload
        crc = frame_crc(body, len(body), self.crc_extra)
        out = body + bytes((crc & 0xFF, crc >> 8))
        self._last = (key, out)
        return out
