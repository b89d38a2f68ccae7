"""Datagrams of whole frames: :func:`ocu.link.frames.split` and the endpoint's fast path give
exactly what pymavlink's byte-stream parser gives, signed or not, and anything else falls back
to that parser."""

from __future__ import annotations

from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.link.endpoint import Endpoint, new_mavlink
from ocu.link.frames import split

KEY = bytes(range(32))


def _frame(kind: int, sysid: int, value: int, *, signed: bool, v1: bool = False) -> bytes:
    mav = new_mavlink(sysid, 1)
    if signed:
        mav.signing.secret_key = KEY
        mav.signing.link_id = 0
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 1_000_000 + value
    if kind == 0:
        msg: Any = mavlink.MAVLink_heartbeat_message(2, 3, 129, value, 4, 3)
    elif kind == 1:
        msg = mavlink.MAVLink_global_position_int_message(value, 1, 2, 3, 4, 5, 6, 7, 8)
    else:
        msg = mavlink.MAVLink_statustext_message(6, b"x" * (value % 50), 0, 0)
    return bytes(msg.pack(mav, force_mavlink1=v1))


FRAMES = st.lists(
    st.tuples(st.integers(0, 2), st.integers(1, 254), st.integers(0, 10_000), st.booleans()),
    min_size=1, max_size=6,
)  # fmt: skip


def _fields(msgs: list[Any]) -> list[tuple[str, int, dict[str, Any], bool]]:
    return [(m.get_type(), m.get_srcSystem(), m.to_dict(), m.get_signed()) for m in msgs]


def _endpoint(*, signed: bool) -> tuple[Endpoint, list[Any]]:
    got: list[Any] = []
    ep = Endpoint("memory:t", source_system=255, source_component=190,
                  handler=lambda m, _e: got.append(m))  # fmt: skip
    if signed:
        ep.mav.signing.secret_key = KEY
        ep.mav.signing.allow_unsigned_callback = lambda _m, _i: False
        ep._signing = True
    return ep, got


@settings(max_examples=200, deadline=None)
@given(FRAMES, st.booleans())
def test_split_cuts_at_the_stated_lengths_and_decodes_as_the_parser_does(
    spec: list[tuple[int, int, int, bool]], v1: bool
) -> None:
    frames = [_frame(k, s, v, signed=sig and not v1, v1=v1) for k, s, v, sig in spec]
    data = b"".join(frames)
    assert [bytes(f) for f in split(data) or []] == frames
    ep, got = _endpoint(signed=False)
    ep.feed(data, None)
    reference = new_mavlink(255, 190).parse_buffer(data) or []
    assert _fields(got) == _fields(reference)
    assert len(got) == len(frames) and ep.rx_bad == 0


@settings(max_examples=200, deadline=None)
@given(FRAMES, st.data())
def test_anything_but_whole_frames_is_not_split(
    spec: list[tuple[int, int, int, bool]], data: st.DataObject
) -> None:
    whole = b"".join(_frame(k, s, v, signed=sig) for k, s, v, sig in spec)
    cut = data.draw(st.integers(1, len(whole) - 1))
    assert split(whole[:cut]) is None or whole[:cut] == b"".join(
        bytes(f) for f in split(whole[:cut]) or []
    )  # a cut at a frame boundary is whole frames
    assert split(b"\x00" + whole) is None  # junk before a frame: the parser's job
    assert split(whole + b"\xfd") is None


def test_a_bad_crc_or_a_forged_signature_drops_that_frame_only() -> None:
    good = _frame(1, 7, 1, signed=True)
    bad_crc = bytearray(_frame(1, 7, 2, signed=True))
    bad_crc[12] ^= 0xFF  # a payload byte: the CRC no longer matches
    forged = bytearray(_frame(1, 8, 3, signed=True))
    forged[-1] ^= 0xFF  # the signature's last byte
    unsigned = _frame(1, 9, 4, signed=False)
    ep, got = _endpoint(signed=True)
    ep.feed(good + bytes(bad_crc) + bytes(forged) + unsigned + _frame(0, 7, 5, signed=True), None)
    assert [(m.get_type(), m.get_srcSystem()) for m in got] == [
        ("GLOBAL_POSITION_INT", 7), ("HEARTBEAT", 7)
    ]  # fmt: skip
    assert ep.rx_bad == 3 and ep.rx_packets == 2


def test_junk_in_a_datagram_goes_to_the_parser_which_keeps_the_frames_after_it() -> None:
    ep, got = _endpoint(signed=False)
    ep.feed(b"\x00\x01junk" + _frame(0, 3, 1, signed=False), None)
    assert [m.get_type() for m in got] == ["HEARTBEAT"]
    assert ep.rx_bad == 1  # the junk, as BAD_DATA
