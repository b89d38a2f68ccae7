"""Bad input on the MAVLink receive paths: random bytes and mutated valid packets (bit flips,
truncations, concatenations, junk between frames) from sysids 1..5, compids 1 and 191.

- OCU: :meth:`ocu.link.endpoint.Endpoint.feed` wired to a real :class:`Fleet` with the
  :class:`AgentDecoder`, as ``ocu serve`` wires them. No exception escapes and the fleet stays
  sane: airframes only for systems that sent a valid HEARTBEAT, positions in range or None,
  agent states known labels (or ``state_<n>``), every snapshot strict JSON.
- Agent (``firmware_rules.Link``) and stand-in (a ``sitl.Swarm`` vehicle) only read from
  sockets: the fuzz goes over real UDP on 127.0.0.1, then each must still understand a valid
  message (HEARTBEAT received; PARAM_REQUEST_READ answered).
"""

from __future__ import annotations

import json
import math
import re
import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentState
from firmware_rules._link import Link
from ocu.bus import AgentSaid, Bus, WaypointReached
from ocu.demo import free_udp_ports
from ocu.fleet.fleet import Fleet
from ocu.link.endpoint import Endpoint
from ocu.link.signing import Signing
from sitl import Swarm

KINDS = [
    "HEARTBEAT", "GLOBAL_POSITION_INT", "MISSION_REQUEST_INT", "NAMED_VALUE_INT",
    "NAMED_VALUE_FLOAT", "STATUSTEXT", "MISSION_ITEM_REACHED", "MISSION_CURRENT",
]  # fmt: skip
FUZZ = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
    database=None,
)
LABELS = {s.label for s in AgentState}
SWALLOWED: list[int] = []  #: good heartbeats the agent lost after each fuzz example
SYSIDS = st.integers(1, 5)
COMPIDS = st.sampled_from([mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER])
U8, U16, U32 = st.integers(0, 0xFF), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)
I16, I32 = st.integers(-(2**15), 2**15 - 1), st.integers(-(2**31), 2**31 - 1)
NAMES = st.one_of(
    st.sampled_from([b"SWARM_ID", b"LEG_FROM", b"LEG_TO", b"LEG_RULE", b"ROUNDS", b"TABLE_CRC"]),
    st.sampled_from([b"TABLE_NEW", b"STOP_PEND", b"E_LEFT", b"E_ROUND", b"E_BACK", b"E_NEED"]),
    st.binary(max_size=10),
)
EXTREME_I32 = st.sampled_from([2**31 - 1, -(2**31), 900_000_001, -900_000_001, 1_800_000_001])
FLOATS = st.sampled_from([math.inf, -math.inf, math.nan]) | st.floats(width=32)


def _mav(sysid: int, compid: int) -> Any:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


@st.composite
def valid_packet(draw: st.DrawFn) -> tuple[bytes, int, str, int]:
    """(bytes, sysid, message type, heartbeat MAV_TYPE or -1) of one correctly encoded frame."""
    sysid, compid = draw(SYSIDS), draw(COMPIDS)
    kind = draw(st.sampled_from(KINDS))
    hb_type = -1
    if kind == "HEARTBEAT":
        hb_type = draw(st.sampled_from([2, 2, 2, 13, 18, mavlink.MAV_TYPE_GCS, 0]) | U8)
        msg = mavlink.MAVLink_heartbeat_message(hb_type, draw(U8), draw(U8), draw(U32), draw(U8), 3)
    elif kind == "GLOBAL_POSITION_INT":
        lat = draw(st.integers(-900_000_000, 900_000_000) | EXTREME_I32 | I32)
        lon = draw(st.integers(-1_800_000_000, 1_800_000_000) | EXTREME_I32 | I32)
        msg = mavlink.MAVLink_global_position_int_message(
            draw(U32), lat, lon, draw(I32), draw(I32), draw(I16), draw(I16), draw(I16), draw(U16)
        )
    elif kind == "MISSION_REQUEST_INT":
        msg = mavlink.MAVLink_mission_request_int_message(255, draw(U8), draw(U16), draw(U8))
    elif kind == "NAMED_VALUE_INT":
        msg = mavlink.MAVLink_named_value_int_message(draw(U32), draw(NAMES), draw(I32))
    elif kind == "NAMED_VALUE_FLOAT":
        msg = mavlink.MAVLink_named_value_float_message(draw(U32), draw(NAMES), draw(FLOATS))
    elif kind == "STATUSTEXT":
        text = draw(st.binary(max_size=50))
        msg = mavlink.MAVLink_statustext_message(draw(U8), text, draw(U16), draw(U8))
    elif kind == "MISSION_ITEM_REACHED":
        msg = mavlink.MAVLink_mission_item_reached_message(draw(U16))
    else:
        msg = mavlink.MAVLink_mission_current_message(draw(U16))
    return bytes(msg.pack(_mav(sysid, compid))), sysid, kind, hb_type


def _mutate(data: bytes, draw: st.DrawFn) -> bytes:
    op = draw(st.sampled_from(["flip", "truncate", "junk", "chop_tail", "dup"]))
    buf = bytearray(data)
    if op == "flip" and buf:
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(buf) - 1))
            buf[i] ^= 1 << draw(st.integers(0, 7))
    elif op == "truncate":
        buf = buf[: draw(st.integers(0, len(buf)))]
    elif op == "junk":
        at = draw(st.integers(0, len(buf)))
        buf[at:at] = draw(st.binary(min_size=1, max_size=20))
    elif op == "chop_tail" and buf:
        buf = buf[draw(st.integers(0, len(buf) - 1)) :]
    else:
        buf = buf + buf
    return bytes(buf)


@st.composite
def datagram(draw: st.DrawFn) -> tuple[bytes, set[int]]:
    """One UDP datagram, and the sysids a valid non-GCS HEARTBEAT in it may have introduced."""
    parts: list[bytes] = []
    introduced: set[int] = set()
    for _ in range(draw(st.integers(1, 4))):
        choice = draw(st.sampled_from(["random", "magic", "valid", "mutated"]))
        if choice == "random":
            parts.append(draw(st.binary(max_size=300)))
        elif choice == "magic":  # random bodies behind real MAVLink 1/2 start bytes
            parts.append(draw(st.sampled_from([b"\xfd", b"\xfe"])) + draw(st.binary(max_size=60)))
        else:
            data, sysid, kind, hb_type = draw(valid_packet())
            if kind == "HEARTBEAT" and hb_type != mavlink.MAV_TYPE_GCS:
                introduced.add(sysid)
            parts.append(data if choice == "valid" else _mutate(data, draw))
    return b"".join(parts), introduced


class Wired:
    """An OCU receive path as ``ocu serve`` builds it: endpoint -> fleet -> agent decoder."""

    def __init__(self) -> None:
        self.reached: list[tuple[int, int]] = []
        self.said: list[tuple[int, int, str]] = []
        bus = Bus()
        bus.subscribe(WaypointReached, self._reached)
        bus.subscribe(AgentSaid, self._said)
        self.fleet = Fleet(lost_after_s=3.0, bus=bus)
        self.endpoint = Endpoint(
            "udpin:127.0.0.1:0",
            source_system=255,
            source_component=190,
            handler=lambda msg, ep: self.fleet.handle(msg),
        )

    def _reached(self, e: WaypointReached) -> None:
        self.reached.append((e.airframe.sysid, e.seq))

    def _said(self, e: AgentSaid) -> None:
        assert isinstance(e.text, str)
        self.said.append((e.airframe.sysid, e.severity, e.text))

    def close(self) -> None:
        self.endpoint.close()


def assert_sane(fleet: Fleet, introduced: set[int]) -> None:
    assert set(fleet.airframes) <= introduced, (set(fleet.airframes), introduced)
    for af in fleet.airframes.values():
        assert af.lat is None or -90.0 <= af.lat <= 90.0, af.lat
        assert af.lon is None or -180.0 <= af.lon <= 180.0, af.lon
        state = af.agent.label
        assert state == "unknown" or state in LABELS or re.fullmatch(r"state_\d+", state), state
        for name in ("energy_left", "energy_round", "energy_back", "energy_need"):
            value = getattr(af.agent, name)
            assert value is None or math.isfinite(value), (name, value)
    json.dumps(fleet.snapshot(), allow_nan=False)  # what the API and the stream send


@FUZZ
@given(st.sets(SYSIDS, max_size=5), st.lists(datagram(), min_size=1, max_size=8))
def test_ocu_receive_path_survives_and_stays_sane(
    known: set[int], datagrams: list[tuple[bytes, set[int]]]
) -> None:
    wired = Wired()
    try:
        for sysid in known:  # systems already heard, so the fuzz reaches their state
            for compid in (1, 191):
                hb = mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(sysid, compid))
                wired.endpoint.feed(bytes(hb), ("127.0.0.1", 14550))
        introduced = set(known)
        for data, sysids in datagrams:
            introduced |= sysids
            wired.endpoint.feed(data, ("127.0.0.1", 14550))  # must not raise
            assert_sane(wired.fleet, introduced)
        assert wired.endpoint.rx_packets + wired.endpoint.rx_bad >= 0
        # the path still works: a clean heartbeat from a new system is heard
        hb = mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(42, 1))
        wired.endpoint.feed(bytes(hb), ("127.0.0.1", 14551))
        assert 42 in wired.fleet.airframes
    finally:
        wired.close()


@FUZZ
@given(st.lists(valid_packet(), min_size=1, max_size=40))
def test_well_formed_frames_with_extreme_fields_keep_state_sane(
    packets: list[tuple[bytes, int, str, int]],
) -> None:
    """Correct CRCs, hostile contents: every field at any value its type allows."""
    wired = Wired()
    try:
        for sysid in range(1, 6):
            for compid in (1, 191):
                hb = mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(sysid, compid))
                wired.endpoint.feed(bytes(hb), ("127.0.0.1", 14550))
        for data, *_ in packets:
            wired.endpoint.feed(data, ("127.0.0.1", 14550))
            assert_sane(wired.fleet, set(range(1, 6)))
        assert wired.endpoint.rx_bad == 0
    finally:
        wired.close()


def test_valid_packets_are_understood() -> None:
    """Control for the fuzz above: unmutated frames do reach the fleet and the agent decoder."""
    wired = Wired()
    try:
        frames = [
            mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(3, 1)),
            mavlink.MAVLink_heartbeat_message(18, 8, 0, 4, 4, 3).pack(_mav(3, 191)),
            mavlink.MAVLink_global_position_int_message(
                0, 401_234_567, -740_000_000, 0, 30_000, 0, 0, 0, 65535
            ).pack(_mav(3, 1)),
            mavlink.MAVLink_named_value_int_message(0, b"SWARM_ID", 2).pack(_mav(3, 191)),
            mavlink.MAVLink_statustext_message(6, b"hello", 0, 0).pack(_mav(3, 191)),
        ]
        wired.endpoint.feed(b"".join(bytes(f) for f in frames), ("127.0.0.1", 1))
        af = wired.fleet.airframes[3]
        assert af.lat == pytest.approx(40.1234567) and af.lon == pytest.approx(-74.0)
        assert af.agent.state is AgentState.FLYING and af.agent.swarm_id == 2
        assert wired.said == [(3, 6, "hello")]
    finally:
        wired.close()


# -- the onboard agent's link and the stand-in: over real UDP ----------------------------------


@pytest.fixture(scope="module")
def sender() -> Iterator[socket.socket]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    try:
        yield s
    finally:
        s.close()


@pytest.fixture(scope="module")
def agent_link() -> Iterator[tuple[Link, int]]:
    (port,) = free_udp_ports(1)
    link = Link(f"udpin:127.0.0.1:{port}")
    try:
        yield link, port
    finally:
        link.close()


@FUZZ
@given(st.lists(datagram(), min_size=1, max_size=6))
def test_agent_link_survives_fuzz(
    agent_link: tuple[Link, int], sender: socket.socket, datagrams: list[tuple[bytes, set[int]]]
) -> None:
    link, port = agent_link
    for data, _ in datagrams:
        if data:
            sender.sendto(data[:65000], ("127.0.0.1", port))
    for msg in link.poll(0.05):  # must not raise
        assert msg.get_type() != "BAD_DATA"
    # On UDP the agent's parser drops what a truncated datagram left behind, so the very first
    # good frame after the fuzz is heard (it used to swallow up to 14 heartbeats).
    hb = bytes(mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(7, 1)))
    for sent in range(1, 31):
        sender.sendto(hb, ("127.0.0.1", port))
        if any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 7 for m in link.poll(0.1)):
            SWALLOWED.append(sent - 1)
            break
    else:
        pytest.fail("the agent's link no longer understands a HEARTBEAT")
    assert SWALLOWED[-1] == 0, SWALLOWED[-1]


@pytest.fixture(scope="module")
def vehicle() -> Iterator[tuple[int, int]]:
    swarm = Swarm(vehicles=1, home="40.0,-74.0", base_port=0, speedup=1.0).start()
    try:
        info = swarm.vehicles[0]
        yield info.gcs_port, info.companion_port
    finally:
        swarm.stop()


def _param_answered(sock: socket.socket, port: int, mav: Any) -> bool:
    req = mavlink.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1)
    parser = _mav(255, 190)
    for _ in range(3):
        sock.sendto(bytes(req.pack(mav)), ("127.0.0.1", port))
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            try:
                data, _ = sock.recvfrom(65536)
            except TimeoutError:
                break
            for m in parser.parse_buffer(data) or ():
                if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 1:
                    return True
    return False


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
    database=None,
)
@given(st.lists(datagram(), min_size=1, max_size=6), st.booleans())
def test_stand_in_vehicle_survives_fuzz(
    vehicle: tuple[int, int],
    sender: socket.socket,
    datagrams: list[tuple[bytes, set[int]]],
    companion: bool,
) -> None:
    gcs_port, companion_port = vehicle
    target = companion_port if companion else gcs_port
    for data, _ in datagrams:
        if data:
            sender.sendto(data[:65000], ("127.0.0.1", target))
    assert _param_answered(sender, gcs_port, _mav(255, 190)), "the vehicle stopped answering"


@pytest.mark.parametrize(
    ("kind", "fields"),
    [
        ("position", (2**31 - 1, 0)),  # lat 214.7 deg
        ("position", (0, -(2**31))),  # lon -214.7 deg
        ("energy", math.inf),
        ("energy", -math.inf),
        ("energy", math.nan),
    ],
)
def test_impossible_values_never_reach_the_fleet(kind: str, fields: Any) -> None:
    """Found by the fuzzer: an impossible fix was stored (and given to the safety monitor),
    and an infinite energy figure made the drones payload invalid JSON."""
    wired = Wired()
    try:
        good = [
            mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(3, 1)),
            mavlink.MAVLink_heartbeat_message(18, 4, 0, 4, 4, 3).pack(_mav(3, 191)),
            mavlink.MAVLink_global_position_int_message(
                0, 400_000_000, -740_000_000, 0, 30_000, 0, 0, 0, 65535
            ).pack(_mav(3, 1)),
        ]
        wired.endpoint.feed(b"".join(bytes(g) for g in good), None)
        if kind == "position":
            bad = mavlink.MAVLink_global_position_int_message(
                0, fields[0], fields[1], 0, 0, 0, 0, 0, 65535
            ).pack(_mav(3, 1))
        else:
            bad = mavlink.MAVLink_named_value_float_message(0, b"E_LEFT", fields).pack(_mav(3, 191))
        wired.endpoint.feed(bytes(bad), None)
        af = wired.fleet.airframes[3]
        assert (af.lat, af.lon) == (pytest.approx(40.0), pytest.approx(-74.0))  # the last good
        assert af.agent.energy_left is None
        assert_sane(wired.fleet, {3})
    finally:
        wired.close()


@pytest.mark.parametrize("leftover", [b"\xfd", b"\xfe\x20", b"\xfd\xff\x00\x00"])
def test_a_truncated_datagram_does_not_swallow_the_next(leftover: bytes) -> None:
    """Found by the fuzzer: the OCU's parser kept a truncated frame across datagrams, and the
    next datagram's heartbeat was read as its continuation (lost)."""
    wired = Wired()
    try:
        wired.endpoint.feed(leftover, ("127.0.0.1", 1))
        hb = mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(_mav(4, 1))
        wired.endpoint.feed(bytes(hb), ("127.0.0.1", 1))
        assert 4 in wired.fleet.airframes
        assert wired.endpoint.rx_bad == 1
    finally:
        wired.close()


RADIO_STATUS = st.builds(
    lambda sysid, f: bytes(mavlink.MAVLink_radio_status_message(*f).pack(_mav(sysid, 68))),
    SYSIDS,
    st.tuples(U8, U8, U8, U8, U8, U16, U16),
)


@FUZZ
@given(st.lists(st.one_of(valid_packet().map(lambda p: p[0]), RADIO_STATUS), min_size=1))
def test_a_signed_link_takes_nothing_unsigned(packets: list[bytes]) -> None:
    """With a key, no unsigned frame — of any kind, the RADIO_STATUS the spec lets through
    included — reaches the fleet or moves a system's route; the signed systems still do."""
    from firmware_rules import signing_now

    key = bytes(range(32))
    wired = Wired()
    try:
        wired.endpoint.setup_signing(Signing(key, signing_now()), link_id=0)
        signer = _mav(3, 1)
        signer.signing.secret_key, signer.signing.sign_outgoing = key, True
        signer.signing.link_id, signer.signing.timestamp = 0, signing_now()
        real = ("127.0.0.1", 14550)
        hb = mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)
        wired.endpoint.feed(bytes(hb.pack(signer)), real)
        before = wired.fleet.snapshot()
        for data in packets:
            wired.endpoint.feed(data, ("127.0.0.1", 40000))  # the forger
        assert wired.fleet.snapshot() == before
        assert wired.endpoint._peers == {3: real}
        wired.endpoint.feed(bytes(hb.pack(signer)), real)
        assert wired.fleet.airframes[3].last_seen >= before[0]["last_seen"]
    finally:
        wired.close()
