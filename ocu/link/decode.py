"""Unsigned MAVLink 2 frames decoded into pymavlink's own message objects, with less work.

Ingest is most of the OCU's time under the GIL: with 1000 live drones 14 000 messages a second,
and ``MAVLink.decode`` was over half of that (a py-spy profile of ``bench/ocu_rest.py``: 35 %
of every sample holding the GIL). pymavlink's decode does its work per message in Python that
does not change from one message of a kind to the next: the CRC buffer built by slicing and
appending, the field order re-derived, the message built through two ``__init__`` calls that
set a dozen attributes one by one. :class:`Decoder` works that out once per message id and
then, per frame, checks the CRC with the same C routine, unpacks with the same ``struct``, and
fills the object's ``__dict__`` in one step.

What comes out is the object pymavlink's decode gives: the same class, fields, header, buffer,
payload, CRC and flags (the property test ``tests/ocu/test_decode.py`` compares them across
the dialect's messages). Frames it does not take go to ``MAVLink.decode`` unchanged: signed
frames, MAVLink 1, unknown ids and any endpoint with a signing key -- except a frame the
endpoint has verified itself, CRC and signature (``verified=True``, its fast path for mission
requests): checking that signature again would reject the frame as a replay of itself. The CRC
is :func:`ocu.link.frames.frame_crc` (C with or without ``fastcrc``). A bad CRC raises
``MAVError`` as pymavlink's does.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.link.frames import MAGIC_V2, SIGNED, frame_crc

Buffer = bytes | bytearray | memoryview
_SIGNATURE = 13
_new = object.__new__
_Header = mavlink.MAVLink_header
#: the attributes of a decoded message that are the frame's, not the message kind's
_PER_FRAME = ("_header", "_msgbuf", "_payload", "_crc")


class _Kind:
    """What decoding one message id needs, worked out once."""

    __slots__ = ("base", "cls", "extra", "names", "order", "plain", "size", "strings", "unpack")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.extra: int = cls.crc_extra
        self.size: int = cls.unpacker.size
        self.unpack: Callable[[Buffer], tuple[Any, ...]] = cls.unpacker.unpack
        self.names: list[str] = list(cls.fieldnames)
        self.order = _reorder(cls)
        zero = self.order(self.unpack(bytes(self.size)))
        #: fields pymavlink strips of trailing NULs (char and char arrays: bytes)
        self.strings = [i for i, v in enumerate(zero) if isinstance(v, bytes)]
        # the kind's own attributes, as pymavlink's two __init__ calls leave them
        sample = cls(*zero)
        own = vars(sample)
        self.base = {k: v for k, v in own.items() if k not in set(self.names)}
        for key in _PER_FRAME:
            self.base.pop(key, None)
        self.base["_signed"] = False
        self.base["_link_id"] = None
        #: the constructor only stores its arguments: its ``__dict__`` can be filled at once.
        #: Not so for strings (pymavlink keeps ``_text_raw`` and decodes ``text``).
        self.plain = not self.strings and set(own) == set(self.base) | set(self.names) | {
            k for k in _PER_FRAME if k in own
        }


def _reorder(cls: Any) -> Callable[[tuple[Any, ...]], list[Any]]:
    """The wire order (largest type first) back to the message's field order, as pymavlink's
    decode does it: a list per array field, bytes for char arrays."""
    orders, lengths = list(cls.orders), list(cls.lengths)
    if sum(lengths) == len(lengths):  # no arrays
        if len(orders) == 1:
            only = orders[0]
            return lambda t: [t[only]]
        pick = operator.itemgetter(*orders)
        return lambda t: list(pick(t))
    spans: list[tuple[int, int]] = []
    for order in orders:
        tip = sum(lengths[:order])
        spans.append((tip, lengths[order]))

    def reorder(t: tuple[Any, ...]) -> list[Any]:
        out: list[Any] = []
        for tip, n in spans:
            field = t[tip]
            out.append(field if n == 1 or isinstance(field, bytes) else list(t[tip : tip + n]))
        return out

    return reorder


class Decoder:
    """Decodes the frames of one pymavlink ``MAVLink`` codec (its signing state decides)."""

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self._kinds: dict[int, _Kind | None] = {}

    def kind(self, msgid: int) -> _Kind | None:
        try:
            return self._kinds[msgid]
        except KeyError:
            cls = mavlink.mavlink_map.get(msgid)
            made = _Kind(cls) if cls is not None else None
            self._kinds[msgid] = made
            return made

    def decode(self, frame: bytearray, *, verified: bool = False) -> Any:
        """The message in ``frame`` (one whole frame), as ``MAVLink.decode`` gives it.

        ``verified``: the caller has checked this frame's CRC and, on a link with a signing
        key, its signature (recording the stream's timestamp as ``MAVLink.decode`` would)."""
        flags = frame[2]
        keyed = self.mav.signing.secret_key is not None
        signed = keyed and verified and flags == SIGNED
        if frame[0] != MAGIC_V2 or flags != (SIGNED if signed else 0) or (keyed and not signed):
            return self.mav.decode(frame)  # pymavlink's checks: signature, flags, MAVLink 1
        mlen = frame[1]
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        kind = self.kind(msgid)
        end = len(frame) - _SIGNATURE if signed else len(frame)  # where the CRC field ends
        if kind is None or mlen != end - 12:
            return self.mav.decode(frame)  # unknown id or a bad length: its own answer
        crc = frame[end - 2] | frame[end - 1] << 8
        if frame_crc(frame, end - 2, kind.extra) != crc:
            raise mavlink.MAVError(f"invalid MAVLink CRC in msgID {msgid} 0x{crc:04x}")
        view = memoryview(frame)  # no copies: struct reads buffers
        try:
            if mlen == kind.size:
                unpacked = kind.unpack(view[10 : end - 2])
            elif mlen < kind.size:  # MAVLink 2 trims trailing zeros
                unpacked = kind.unpack(bytes(view[10 : end - 2]) + bytes(kind.size - mlen))
            else:
                unpacked = kind.unpack(view[10 : 10 + kind.size])
        finally:
            view.release()  # the buffer stays resizable, as pymavlink leaves it
        values = kind.order(unpacked)
        for i in kind.strings:
            values[i] = values[i].rstrip(b"\x00")
        header = _new(_Header)
        header.__dict__ = {
            "mlen": mlen, "seq": frame[4], "srcSystem": frame[5], "srcComponent": frame[6],
            "msgId": msgid, "incompat_flags": flags, "compat_flags": frame[3],
        }  # fmt: skip
        if kind.plain:
            msg = _new(kind.cls)
            state = kind.base.copy()
            state.update(zip(kind.names, values, strict=True))
            msg.__dict__ = state
        else:
            msg = kind.cls(*values)
            msg._signed, msg._link_id = False, None
        if signed:
            msg._signed, msg._link_id = True, frame[-_SIGNATURE]
        msg._header = header
        msg._msgbuf = frame
        msg._payload = frame[6 : end - 2]  # sic: pymavlink's offset, for MAVLink 1 and 2 alike
        msg._crc = crc
        return msg
