"""Whole MAVLink frames in one datagram, decoded without the byte-stream parser.

A UDP datagram from an autopilot holds whole frames (ArduCopter sends one per datagram; the
stand-in may pack several). pymavlink's ``parse_buffer`` is a byte-stream state machine: it
copies the buffer per frame and calls itself once more per frame to learn there is no next
one, which is about 40 % of its cost per message. :func:`split` cuts a datagram at the frame
lengths its headers state; each frame then goes straight to ``MAVLink.decode``, which checks
the CRC and the signature exactly as ``parse_buffer`` would. A datagram that is not exactly
whole frames (a truncated or garbled one) gives None: the endpoint then takes the byte-stream
path, which reports the bad bytes as before.
"""

from __future__ import annotations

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
        frames.append(bytearray(data[i : i + size]))
        i += size
    return frames
