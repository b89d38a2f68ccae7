"""The upload's fast path: items packed once per table (byte for byte what pymavlink packs,
signed and unsigned), mission requests answered by the endpoint from the bytes only once their
CRC and signature are verified, and the whole upload still exact over memory: links (with an
id offset, signed, in the tlog)."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import signing_now
from ocu.link import endpoint as endpoint_module
from ocu.link.decode import Decoder
from ocu.link.endpoint import Endpoint, answered, new_mavlink
from ocu.link.frames import SIGNED, Packed, crc16, frame_crc, sign
from ocu.link.hub import LinkHub
from ocu.link.mission import MISSION, Item, packed_item, upload
from ocu.link.signing import Signing

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
FENCE = mavlink.MAV_MISSION_TYPE_FENCE


def _signed_mav(sysid: int, compid: int, key: bytes = KEY, stamp: int | None = None) -> Any:
    mav = new_mavlink(sysid, compid)
    mav.signing.secret_key = key
    mav.signing.link_id = 0
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = signing_now() if stamp is None else stamp
    return mav


def _item_msg(it: Item, target: int, compid: int, mission_type: int) -> Any:
    return mavlink.MAVLink_mission_item_int_message(
        target, compid, it.seq, it.frame, it.command, 0, 1, it.param1, 0, 0, 0,
        round(it.lat * 1e7), round(it.lon * 1e7), float(it.alt), mission_type,
    )  # fmt: skip


# -- the checksum ---------------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc16_is_pymavlinks_x25crc(data: bytes, start: int) -> None:
    slow = mavlink.x25crc()
    slow.crc = start
    slow.accumulate(data)
    assert crc16(data, start) == slow.crc
    assert crc16(bytearray(data)) == mavlink.x25crc(data).crc


def test_frame_crc_is_the_crc_pymavlink_puts_in_the_frame() -> None:
    mav = new_mavlink(3, 1)
    for msg in (
        mav.mission_request_int_encode(255, 190, 7, 0),
        mav.heartbeat_encode(2, 3, 0, 0, 4),
        mav.statustext_encode(6, b"hello"),
    ):
        buf = bytes(msg.pack(mav))
        end = len(buf) - 2
        assert frame_crc(buf, end, msg.crc_extra) == buf[end] | buf[end + 1] << 8


# -- frames packed once ---------------------------------------------------------------------------
ITEMS = st.builds(
    Item,
    seq=st.integers(0, 65535),
    lat=st.one_of(st.just(0.0), st.floats(-90, 90)),
    lon=st.one_of(st.just(0.0), st.floats(-180, 180)),
    alt=st.one_of(st.just(0.0), st.floats(-1000, 10_000)),
    command=st.sampled_from([mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, 0]),
    frame=st.sampled_from([0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3]),
    param1=st.one_of(st.just(0.0), st.floats(-1e6, 1e6, width=32)),
)


@settings(max_examples=300, deadline=None)
@given(
    ITEMS,
    st.integers(0, 255),  # target system (0: trimmed along with the zeros after it)
    st.integers(0, 255),  # target component
    st.sampled_from([0, 1, 2]),  # mission type: 0 is a trailing zero MAVLink 2 trims
    st.integers(0, 255),  # the sender's sequence number
    st.integers(1, 255),
    st.integers(0, 255),
    st.booleans(),
    st.integers(1_000_000, 2**48 - 2),
    st.integers(0, 255),
)
def test_a_packed_item_frames_as_pymavlink_packs_it(
    it: Item, target: int, compid: int, mission_type: int, seq: int, src: int, comp: int,
    signed: bool, stamp: int, link_id: int,
) -> None:  # fmt: skip
    mav = _signed_mav(src, comp, stamp=stamp) if signed else new_mavlink(src, comp)
    mav.seq = seq
    if signed:
        mav.signing.link_id = link_id
    expected = bytes(_item_msg(it, target, compid, mission_type).pack(mav))
    packed = packed_item(it, target, compid, mission_type)
    core = packed.frame(seq, src, comp, SIGNED if signed else 0)
    fast = sign(core, KEY, link_id, stamp) if signed else core
    assert fast == expected
    assert packed.frame(seq, src, comp, SIGNED if signed else 0) is core  # made once


def test_a_payload_of_zeros_keeps_one_byte_as_pymavlink_does() -> None:
    mav = new_mavlink(1, 1)
    msg = mavlink.MAVLink_mission_request_int_message(0, 0, 0, 0)
    packed = Packed(msg.id, msg.crc_extra, bytes(5))
    assert packed.payload == b"\x00"
    assert packed.frame(0, 1, 1, 0) == bytes(msg.pack(mav))


def _memory_endpoint(signing: Signing | None = None) -> tuple[Endpoint, list[bytes], list[Any]]:
    sent: list[bytes] = []
    got: list[Any] = []
    ep = Endpoint(
        "memory:t", source_system=255, source_component=190,
        handler=lambda m, _e: got.append(m),
    )  # fmt: skip
    ep.attach(sent.append)
    if signing is not None:
        ep.setup_signing(signing, link_id=3)
    return ep, sent, got


@pytest.mark.parametrize("signed", [False, True])
def test_an_endpoint_sends_a_packed_item_as_the_message_itself(signed: bool) -> None:
    """Same bytes as ``Endpoint.send`` of the pymavlink message, in the same signing state (a
    timestamp ahead of the clock, so following the clock leaves it alone)."""
    stamp = signing_now() + 3600 * 100_000
    it = Item(seq=5, lat=40.0001, lon=-74.0002, alt=30.0)
    slow, by_msg, _ = _memory_endpoint(Signing(KEY, stamp) if signed else None)
    fast, by_packed, _ = _memory_endpoint(Signing(KEY, stamp) if signed else None)
    for _ in range(3):  # the signing timestamp moves on alike
        slow.send(_item_msg(it, 1, 1, MISSION), 1)
        fast.send_packed(packed_item(it, 1, 1, MISSION), 1)
    assert by_packed == by_msg and len(set(by_msg)) == (3 if signed else 1)
    assert slow.signing_timestamp == fast.signing_timestamp


# -- the fast path answers only verified requests ------------------------------------------------
class _Answers:
    """What an upload registers with the endpoint: records the requests it is asked."""

    def __init__(self) -> None:
        self.asked: list[int] = []
        self.packed = packed_item(Item(seq=0, lat=40.0, lon=-74.0, alt=30.0), 1, 1, MISSION)

    def __call__(self, seq: int) -> Packed | None:
        self.asked.append(seq)
        return self.packed


def _request(mav: Any, seq: int, *, mission_type: int = MISSION, plain: bool = False) -> bytes:
    enc = mav.mission_request_encode if plain else mav.mission_request_int_encode
    return bytes(enc(255, 190, seq, mission_type).pack(mav))


@pytest.mark.parametrize("plain", [False, True], ids=["MISSION_REQUEST_INT", "MISSION_REQUEST"])
def test_a_good_request_is_answered_at_once_then_delivered(plain: bool) -> None:
    ep, sent, got = _memory_endpoint()
    fn = _Answers()
    ep.answer(1, 1, MISSION, fn)
    ep.feed(_request(new_mavlink(1, 1), 4, plain=plain), None)
    assert fn.asked == [4]
    assert sent == [fn.packed.frame(0, 255, 190, 0)]
    # the request still reaches the hub (listeners, the waiter), marked as answered
    assert len(got) == 1 and got[0].seq == 4 and answered(got[0])
    assert ep.rx_packets == 1 and ep.rx_bad == 0


def test_a_request_with_a_bad_crc_is_not_answered() -> None:
    ep, sent, got = _memory_endpoint()
    fn = _Answers()
    ep.answer(1, 1, MISSION, fn)
    frame = bytearray(_request(new_mavlink(1, 1), 4))
    frame[-1] ^= 0x55
    ep.feed(bytes(frame), None)
    frame = bytearray(_request(new_mavlink(1, 1), 4))
    frame[10] ^= 0x01  # the payload (seq) changed under the CRC
    ep.feed(bytes(frame), None)
    assert fn.asked == [] and sent == [] and got == []
    assert ep.rx_bad == 2


def test_requests_of_other_senders_or_plans_are_left_to_the_hub() -> None:
    ep, sent, got = _memory_endpoint()
    fn = _Answers()
    ep.answer(1, 1, MISSION, fn)
    ep.feed(_request(new_mavlink(2, 1), 0), None)  # another system
    ep.feed(_request(new_mavlink(1, 2), 0), None)  # another component
    ep.feed(_request(new_mavlink(1, 1), 0, mission_type=FENCE), None)  # another plan
    assert fn.asked == [] and sent == []
    assert len(got) == 3 and not any(answered(m) for m in got)
    ep.stop_answering(1, 1, MISSION, fn)
    ep.feed(_request(new_mavlink(1, 1), 0), None)
    assert fn.asked == [] and sent == [] and not answered(got[-1])


def test_on_a_signed_link_only_a_correctly_signed_request_is_answered() -> None:
    ep, sent, got = _memory_endpoint(Signing(KEY, signing_now()))
    fn = _Answers()
    ep.answer(1, 1, MISSION, fn)
    ep.feed(_request(new_mavlink(1, 1), 0), None)  # unsigned
    ep.feed(_request(_signed_mav(1, 1, OTHER_KEY), 0), None)  # signed with another key
    forged = bytearray(_request(_signed_mav(1, 1), 0))
    forged[-1] ^= 0x01  # a signature that does not match
    ep.feed(bytes(forged), None)
    assert fn.asked == [] and sent == [] and got == []
    assert ep.rx_bad == 3

    vehicle = _signed_mav(1, 1)
    good = _request(vehicle, 2)
    ep.feed(good, None)
    assert fn.asked == [2] and len(sent) == 1
    assert len(got) == 1 and got[0].get_signed() and answered(got[0])
    # the answer is signed with our key: the vehicle takes it
    back = vehicle.decode(bytearray(sent[0]))
    assert back.get_type() == "MISSION_ITEM_INT" and back.get_signed()
    ep.feed(good, None)  # a replay of it
    assert fn.asked == [2] and len(sent) == 1 and len(got) == 1


def test_a_verified_signed_frame_decodes_as_pymavlink_decodes_it() -> None:
    vehicle = _signed_mav(1, 1)
    frames = [
        _request(vehicle, 300),
        _request(vehicle, 0, mission_type=FENCE, plain=True),
        bytes(vehicle.statustext_encode(6, b"PreArm: Need Position Estimate").pack(vehicle)),
    ]
    for frame in frames:
        slow = _signed_mav(255, 190).decode(bytearray(frame))  # verifies the signature itself
        fast = Decoder(_signed_mav(255, 190)).decode(bytearray(frame), verified=True)
        assert type(fast) is type(slow)
        a, b = vars(fast), vars(slow)
        assert a.keys() == b.keys()
        for key in a:
            if key == "_header":
                assert vars(a[key]) == vars(b[key])
            else:
                assert a[key] == b[key], key


# -- whole uploads over memory links --------------------------------------------------------------
class _Vehicle:
    """A mission receiver on a memory: link: asks for every item in turn (MISSION_REQUEST, as
    ArduCopter does), checks each one, acks the last. Drops the first item listed in ``lose``
    once (the OCU's retry must bring it)."""

    def __init__(
        self, ep: Endpoint, sysid: int, *, key: bytes | None = None, lose: tuple[int, ...] = ()
    ) -> None:
        self.ep, self.sysid = ep, sysid
        self.mav = _signed_mav(sysid, 1, key) if key else new_mavlink(sysid, 1)
        self.ocu = _signed_mav(255, 190, key) if key else new_mavlink(255, 190)  # to decode ours
        self.count = 0
        self.items: dict[int, Any] = {}
        self.requests: list[int] = []
        self.answers: list[int] = []
        self.lose = set(lose)
        self.bytes_in = 0  #: all the OCU sent
        self.bytes_out = 0  #: all we sent
        self.done = threading.Event()
        self.lock = threading.Lock()

    def heard(self, data: bytes) -> None:  # the OCU endpoint's peer: on its sending thread
        self.bytes_in += len(data)
        msg = self.ocu.decode(bytearray(data))
        kind = msg.get_type()
        with self.lock:
            if kind == "MISSION_COUNT" and msg.target_system == self.sysid:
                self.count = msg.count
                self._ask(0)
            elif kind == "MISSION_ITEM_INT":
                assert msg.target_system == self.sysid  # the wire id, on an id-offset link too
                self.answers.append(msg.seq)
                if msg.seq in self.lose:
                    self.lose.discard(msg.seq)
                    return  # lost: the OCU resends it after its item timeout
                self.items[msg.seq] = msg
                if msg.seq + 1 < self.count:
                    self._ask(msg.seq + 1)
                else:
                    ack = self.mav.mission_ack_encode(255, 190, 0, msg.mission_type)
                    self._send(bytes(ack.pack(self.mav)))
                    self.done.set()

    def _ask(self, seq: int) -> None:
        self.requests.append(seq)
        self._send(bytes(self.mav.mission_request_encode(255, 190, seq, 0).pack(self.mav)))

    def _send(self, frame: bytes) -> None:
        self.bytes_out += len(frame)
        self.ep.receive(frame)


def _table(n: int) -> list[Item]:
    return [
        Item(seq=i, lat=40.0 + i * 1e-5, lon=-74.0 - i * 1e-5, alt=30.0 + i % 5, param1=i % 3)
        for i in range(n)
    ]


@pytest.mark.parametrize("signed", [False, True])
def test_an_upload_answers_each_request_once_with_the_exact_item(
    tmp_path: Path, signed: bool
) -> None:
    tlog = tmp_path / "ocu.tlog"
    hub = LinkHub(
        ["memory:air?id_offset=1000"], tlog=tlog, heartbeat_hz=0.01,
        signing=Signing(KEY, signing_now()) if signed else None,
    )  # fmt: skip
    ep = hub.endpoints[0]
    vehicle = _Vehicle(ep, 7, key=KEY if signed else None)
    ep.attach(vehicle.heard)
    hub.start()
    heard: list[Any] = []
    hub.add_listener(lambda m, src: heard.append((m.get_type(), src)))
    try:
        items = _table(40)
        upload(hub, 1007, 1, items)  # airframe 1007 is system 7 on this link
        assert vehicle.done.is_set()
        assert vehicle.requests == list(range(40)) and vehicle.answers == list(range(40))
        for it in items:
            got = vehicle.items[it.seq]
            assert got.get_signed() is signed
            assert bytes(got.get_msgbuf()[:-13] if signed else got.get_msgbuf()) == (
                packed_item(it, 7, 1, MISSION).frame(
                    got.get_seq(), 255, 190, got._header.incompat_flags
                )
            )
        # every request still reached the listeners, with its airframe id
        assert [s for t, s in heard if t == "MISSION_REQUEST"] == [1007] * 40
        # and the link's load counts every byte both ways, the answers sent by the endpoint too
        deadline = time.monotonic() + 2
        while hub.loads[ep].total_in < vehicle.bytes_out and time.monotonic() < deadline:
            time.sleep(0.01)  # (the ack is delivered on the endpoint's thread)
        assert hub.loads[ep].total_out == vehicle.bytes_in
        assert hub.loads[ep].total_in == vehicle.bytes_out
    finally:
        hub.close()
    # the tlog holds each request and then its answer
    log = mavutil.mavlink_connection(str(tlog))
    order = []
    while (m := log.recv_match()) is not None:
        if m.get_type() in ("MISSION_REQUEST", "MISSION_ITEM_INT"):
            order.append((m.get_type(), m.seq))
    expected = []
    for s in range(40):
        expected += [("MISSION_REQUEST", s), ("MISSION_ITEM_INT", s)]
    assert order == expected


def test_a_lost_item_is_sent_again_and_only_then() -> None:
    hub = LinkHub(["memory:air"], heartbeat_hz=0.01)
    ep = hub.endpoints[0]
    vehicle = _Vehicle(ep, 3, lose=(5,))
    ep.attach(vehicle.heard)
    hub.start()
    try:
        upload(hub, 3, 1, _table(10))
        assert vehicle.requests == list(range(10))
        assert vehicle.answers == [0, 1, 2, 3, 4, 5, 5, 6, 7, 8, 9]  # 5 again: the retry
        assert sorted(vehicle.items) == list(range(10))
    finally:
        hub.close()


def test_a_udp_endpoint_stops_spinning_for_a_slow_vehicle() -> None:
    """After an answer a socket endpoint reads without sleeping for a moment; a vehicle that
    takes longer than that sends it back to sleeping reads (no CPU burnt on a slow link)."""
    hub = LinkHub(["udpin:127.0.0.1:0"], heartbeat_hz=0.01).start()
    ep = hub.endpoints[0]
    port = ep.local_port
    assert port is not None
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.bind(("127.0.0.1", 0))
    veh.settimeout(5.0)
    mav = new_mavlink(4, 1)
    ocu = new_mavlink(255, 190)
    n = 6

    def vehicle() -> None:
        veh.sendto(bytes(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav)), ("127.0.0.1", port))
        while True:
            msg = ocu.decode(bytearray(veh.recv(4096)))
            if msg.get_type() == "MISSION_COUNT":
                seq = 0
            elif msg.get_type() == "MISSION_ITEM_INT":
                seq = msg.seq + 1
            else:
                continue
            time.sleep(0.005)  # a slow vehicle: 5 times the spin
            if seq == n:
                out = mav.mission_ack_encode(255, 190, 0, 0)
            else:
                out = mav.mission_request_encode(255, 190, seq, 0)
            veh.sendto(bytes(out.pack(mav)), ("127.0.0.1", port))
            if seq == n:
                return

    t = threading.Thread(target=vehicle, daemon=True)
    t.start()
    try:
        deadline = time.monotonic() + 5
        while 4 not in hub.systems() and time.monotonic() < deadline:
            time.sleep(0.01)
        upload(hub, 4, 1, _table(n))
        t.join(5)
        # the first answer's spin heard nothing in time: the next ones went out without
        assert 0 < ep._spin_skip < endpoint_module.SPIN_BACKOFF
        assert ep._spin_backoff == 2 * endpoint_module.SPIN_BACKOFF  # and the next skip more
    finally:
        hub.close()
        veh.close()


def _udp_endpoint() -> tuple[Endpoint, Any]:
    ep = Endpoint(
        "udpin:127.0.0.1:0", source_system=255, source_component=190, handler=lambda m, e: None
    )
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    return ep, peer


def test_a_spin_returns_what_comes_and_gives_way_when_paused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    ep, peer = _udp_endpoint()
    try:
        port = ep.local_port
        assert port is not None
        peer.sendto(b"\xfd datagram", ("127.0.0.1", port))
        time.sleep(0.05)
        ep._spin_until = time.perf_counter() + 1.0
        got = ep._spin()
        assert got is not None and got[0] == b"\xfd datagram" and got[1] == peer.getsockname()
        assert ep._spin_skip == 0 and ep._spin_streak == 1

        t0 = time.perf_counter()  # nothing comes: it gives way after SPIN_S
        ep._spin_until = t0 + endpoint_module.SPIN_S
        assert ep._spin() is None
        assert time.perf_counter() - t0 < 0.1
        assert ep._spin_skip == endpoint_module.SPIN_BACKOFF and ep._spin_streak == 0

        # another task takes this CPU (or the GIL) while it spins: it gives way at once
        monkeypatch.setattr(os, "sched_yield", lambda: time.sleep(0.002))
        t0 = time.perf_counter()
        ep._spin_until = t0 + 1.0
        assert ep._spin() is None
        assert time.perf_counter() - t0 < 0.5
        assert ep._spin_skip == 2 * endpoint_module.SPIN_BACKOFF  # skipping more each time
    finally:
        ep.close()
        peer.close()


def test_seq_and_plan_are_read_from_trimmed_payloads() -> None:
    """The fast path reads seq and mission type from trimmed payloads (zeros dropped)."""
    ep, sent, _ = _memory_endpoint()
    asked: list[int] = []

    def fn(seq: int) -> Packed | None:
        asked.append(seq)
        return None  # declined: left to the hub

    ep.answer(1, 1, MISSION, fn)
    ep.answer(1, 1, FENCE, fn)
    mav = new_mavlink(1, 1)
    for seq in (0, 1, 255, 256, 65535):
        ep.feed(_request(mav, seq), None)
        ep.feed(_request(mav, seq, mission_type=FENCE), None)
    assert asked == [s for s in (0, 1, 255, 256, 65535) for _ in range(2)]
    assert sent == []


def test_random_bytes_never_get_an_answer() -> None:
    ep, sent, _ = _memory_endpoint()
    ep.answer(1, 1, MISSION, _Answers())
    rng = os.urandom(4096)
    good = _request(new_mavlink(1, 1), 9)
    for i in range(0, len(rng) - 16, 16):
        junk = bytearray(good)
        junk[10:12] = rng[i : i + 2]  # another seq under the old CRC
        junk[-2:] = rng[i + 2 : i + 4]  # and a random CRC: right about once in 65536
        if bytes(junk) != good and frame_crc(junk, len(junk) - 2, 196) != (
            junk[-2] | junk[-1] << 8
        ):
            ep.feed(bytes(junk), None)
    assert sent == []
