"""The fast decoder (:mod:`ocu.link.decode`) gives exactly the object pymavlink's own
``MAVLink.decode`` gives, for every message of the dialect, any payload bytes and any trimmed
length; and it hands to pymavlink what it does not take itself."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.link.decode import Decoder
from ocu.link.endpoint import new_mavlink

IDS = sorted(mavlink.mavlink_map)


def _frame(
    msgid: int, payload: bytes, *, seq: int, sysid: int, comp: int, compat: int
) -> bytearray:
    """A MAVLink 2 frame as a sender builds it, with the right CRC for ``payload``."""
    cls = mavlink.mavlink_map[msgid]
    head = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, compat, seq, sysid, comp, msgid & 0xFFFF, msgid >> 16
    )
    crc = mavlink.x25crc(head[1:] + payload + bytes([cls.crc_extra])).crc
    return bytearray(head + payload + struct.pack("<H", crc))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _state(msg: Any) -> dict[str, Any]:
    out = {k: v for k, v in vars(msg).items() if k != "_header"}
    out["_header"] = vars(msg._header)
    return out


def _assert_same(fast: Any, slow: Any) -> None:
    assert type(fast) is type(slow)
    a, b = _state(fast), _state(slow)
    assert a.keys() == b.keys()
    for key in a:
        assert _same(a[key], b[key]), (slow.get_type(), key, a[key], b[key])
    assert fast.to_dict().keys() == slow.to_dict().keys()


@settings(max_examples=600, deadline=None)
@given(st.sampled_from(IDS), st.data())
def test_every_message_decodes_as_pymavlink_decodes_it(msgid: int, data: st.DataObject) -> None:
    size = mavlink.mavlink_map[msgid].unpacker.size
    length = data.draw(st.integers(0, size), label="payload length (MAVLink 2 trims zeros)")
    payload = data.draw(st.binary(min_size=length, max_size=length))
    frame = _frame(
        msgid, payload,
        seq=data.draw(st.integers(0, 255)), sysid=data.draw(st.integers(0, 255)),
        comp=data.draw(st.integers(0, 255)), compat=data.draw(st.integers(0, 255)),
    )  # fmt: skip
    fast = Decoder(new_mavlink(255, 190)).decode(bytearray(frame))
    slow = new_mavlink(255, 190).decode(bytearray(frame))
    _assert_same(fast, slow)
    assert fast.get_srcSystem() == slow.get_srcSystem() and fast.get_seq() == slow.get_seq()


def test_packed_telemetry_round_trips() -> None:
    mav = new_mavlink(7, 1)
    msgs = [
        mav.global_position_int_encode(1, 400000000, -740000000, 30000, 1000, 100, -5, 0, 9000),
        mav.battery_status_encode(0, 0, 0, 2500, [4100] * 10, -1, 300, -1, 80),
        mav.statustext_encode(6, b"PreArm: Need Position Estimate"),
        mav.heartbeat_encode(2, 3, 129, 4, 4),
    ]
    decoder = Decoder(new_mavlink(255, 190))
    for msg in msgs:
        frame = bytearray(msg.pack(mav))
        _assert_same(decoder.decode(bytearray(frame)), new_mavlink(255, 190).decode(frame))
    assert decoder.decode(bytearray(msgs[2].pack(mav))).text == "PreArm: Need Position Estimate"


def test_a_bad_crc_raises_as_pymavlink_does() -> None:
    mav = new_mavlink(7, 1)
    frame = bytearray(mav.heartbeat_encode(2, 3, 129, 4, 4).pack(mav))
    frame[12] ^= 0x01
    with pytest.raises(mavlink.MAVError):
        Decoder(new_mavlink(255, 190)).decode(frame)
    with pytest.raises(mavlink.MAVError):
        new_mavlink(255, 190).decode(bytearray(frame))


def test_what_it_does_not_take_goes_to_pymavlink() -> None:
    """MAVLink 1, a signed frame, a signing codec and an unknown id: pymavlink's answer."""
    sender = new_mavlink(7, 1)
    v1 = bytearray(sender.heartbeat_encode(2, 3, 129, 4, 4).pack(sender, force_mavlink1=True))
    unknown = _frame(0, bytes(9), seq=0, sysid=1, comp=1, compat=0)
    unknown[7] = 0xEE  # an id the dialect does not define (CRC now wrong for any kind)
    decoder = Decoder(new_mavlink(255, 190))
    _assert_same(decoder.decode(bytearray(v1)), new_mavlink(255, 190).decode(bytearray(v1)))
    got = decoder.decode(bytearray(unknown))
    assert isinstance(got, mavlink.MAVLink_unknown)
    keyed = new_mavlink(255, 190)
    keyed.signing.secret_key = bytes(32)
    keyed.signing.allow_unsigned_callback = lambda _m, _i: False
    plain = bytearray(sender.heartbeat_encode(2, 3, 129, 4, 4).pack(sender))
    with pytest.raises(mavlink.MAVError, match="signature"):
        Decoder(keyed).decode(plain)  # a signing endpoint refuses an unsigned frame


@pytest.mark.parametrize("fill", [0x00, 0xFF, 0x41])
def test_every_id_of_the_dialect_at_full_length(fill: int) -> None:
    """Each kind once (hypothesis samples kinds, this covers all): zeros, all ones (NaN floats,
    -1 integers) and text."""
    decoder = Decoder(new_mavlink(255, 190))
    for msgid in IDS:
        size = mavlink.mavlink_map[msgid].unpacker.size
        frame = _frame(msgid, bytes([fill]) * size, seq=1, sysid=2, comp=3, compat=0)
        _assert_same(decoder.decode(bytearray(frame)), new_mavlink(255, 190).decode(frame))
