"""The OCU's MAVLink link against the sitl stand-in: one udpin endpoint for many vehicles,
table push and verification, commands, signing, and the .tlog."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.demo import free_block, free_udp_ports
from ocu.errors import CommandError, ConfigError, MissionPushError
from ocu.fleet.airframe import Airframe
from ocu.fleet.fleet import Fleet
from ocu.link.command import command_long, result_name
from ocu.link.endpoint import Endpoint
from ocu.link.hub import LinkHub
from ocu.link.mission import Item, download, push_and_verify
from ocu.link.signing import Signing
from ocu.service.telemetry import STATUS_STREAMS, TelemetryRates
from sitl import Swarm
from tests.service.ocu_process import wait_for

KEY = bytes(range(32))


def _wait_systems(hub: LinkHub, count: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while len(hub.systems()) < count and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(hub.systems()) >= count, hub.systems()


@pytest.fixture
def swarm_and_hub(tmp_path: Path) -> Iterator[tuple[Swarm, LinkHub, Path]]:
    (out,) = free_udp_ports(1)
    base = free_block(30)
    swarm = Swarm(
        vehicles=3, home="40.0,-74.0", base_port=base, speedup=10.0, out=[f"127.0.0.1:{out}"]
    ).start()
    tlog = tmp_path / "ocu.tlog"
    hub = LinkHub([f"udpin:127.0.0.1:{out}"], tlog=tlog).start()
    try:
        _wait_systems(hub, 3)
        yield swarm, hub, tlog
    finally:
        hub.close()
        swarm.stop()


def test_one_endpoint_serves_every_vehicle(swarm_and_hub: tuple[Swarm, LinkHub, Path]) -> None:
    _, hub, tlog = swarm_and_hub
    fleet = Fleet(lost_after_s=60.0)
    hub.add_listener(fleet.handle)
    rates = TelemetryRates(hub=hub, fleet=fleet, streams=STATUS_STREAMS)

    def positions() -> bool:  # streamed only because we ask, as the OCU does
        rates.tick()
        return all((fleet.get(s) or Airframe(s, 0.0)).lat is not None for s in (1, 2, 3))

    wait_for("positions from every vehicle", positions, 20.0)
    items = [
        Item(seq=i, lat=40.0 + i * 1e-5, lon=-74.0 + i * 2e-5, alt=30.0 + i) for i in range(25)
    ]
    for sysid in (1, 2, 3):  # replies go to each vehicle, not to the last sender
        push_and_verify(hub, sysid, 1, items, home_replaced=True)
        back = download(hub, sysid, 1)
        assert [b.key() for b in back[1:]] == [i.key() for i in items[1:]]
    hub.close()
    # the tlog replays with pymavlink: both directions, as MAVProxy writes them
    log = mavutil.mavlink_connection(str(tlog))
    types: set[str] = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "MISSION_COUNT", "MISSION_ITEM_INT", "GLOBAL_POSITION_INT"} <= types


def test_refused_table_names_the_drone(swarm_and_hub: tuple[Swarm, LinkHub, Path]) -> None:
    _, hub, _ = swarm_and_hub
    with pytest.raises(MissionPushError, match="system 7 component 1"):
        push_and_verify(hub, 7, 1, [Item(seq=0, lat=40.0, lon=-74.0, alt=0.0)])


def test_signed_link_commands_a_signing_vehicle(tmp_path: Path) -> None:
    (out,) = free_udp_ports(1)
    base = free_block(10)
    cfg = {"vehicle": [{"home": [40.0, -74.0, 0.0], "signing_key": KEY.hex()}]}
    with Swarm(config=cfg, base_port=base, speedup=10.0, out=[f"127.0.0.1:{out}"]):
        plain = LinkHub([f"udpin:127.0.0.1:{out}"]).start()
        try:  # unsigned: we hear the vehicle, but it ignores our commands
            _wait_systems(plain, 1)
            with pytest.raises(CommandError, match="did not acknowledge"):
                command_long(plain, 1, 1, 511, (33, 100_000), timeout=0.3, retries=1)
        finally:
            plain.close()
        signed = LinkHub([f"udpin:127.0.0.1:{out}"])
        signed.endpoints[0].setup_signing(Signing(KEY, 1), link_id=0)
        signed.start()
        try:
            _wait_systems(signed, 1)
            assert result_name(command_long(signed, 1, 1, 511, (33, 100_000))) == (
                "MAV_RESULT_ACCEPTED"
            )
            assert signed.endpoints[0].signing_timestamp > 1  # moves on with every packet
        finally:
            signed.close()


def test_signing_timestamps_persist_across_restarts(tmp_path: Path) -> None:
    from firmware_rules import signing_now
    from ocu.config import load_mission
    from ocu.service.ocu import OcuService
    from ocu.settings import load_service

    key_file = tmp_path / "key"
    key_file.write_text(KEY.hex())
    (port,) = free_udp_ports(1)
    example = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
    settings = load_service(
        None,
        {
            "db_path": tmp_path / "s.sqlite",
            "signing_key_file": key_file,
            "mavlink": [f"udpin:127.0.0.1:{port}"],
        },
    )
    first = OcuService(settings, load_mission(example)).start()
    time.sleep(1.5)  # a heartbeat or two are signed and sent
    stamp = first.hub.endpoints[0].signing_timestamp
    first.stop()
    second = OcuService(settings, load_mission(example))
    try:
        again = second.hub.endpoints[0].signing_timestamp
        assert again > stamp  # never reuses a timestamp, even if the clock went back
        assert again >= signing_now() - 100_000
        assert second.hub.endpoints[0].mav.signing.secret_key == KEY
    finally:
        second.stop()


def _signed_heartbeat(key: bytes, stamp: int, sysid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.link_id, mav.signing.timestamp = 0, stamp
    msg = mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3)
    return bytes(msg.pack(mav))


def test_signed_endpoint_follows_the_clock_and_resists_a_forged_future_frame() -> None:
    """What a signed OCU sends carries the wall clock's timestamp even if its own counter lags
    (else a vehicle restarted after it would refuse it as a stream from the past), and one
    forged frame with a far-future timestamp does not lock a real vehicle out."""
    from firmware_rules import signing_now

    got: list[Any] = []
    (port,) = free_udp_ports(1)
    ep = Endpoint(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
        handler=lambda m, _ep: got.append(m),
    )  # fmt: skip
    ep.setup_signing(Signing(KEY, signing_now() - 300 * 100_000), link_id=0)  # 5 min behind
    ep.start()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    try:
        future = signing_now() + 3600 * 100_000
        vehicle.sendto(_signed_heartbeat(bytes(32), future), ("127.0.0.1", port))  # wrong key
        vehicle.sendto(_signed_heartbeat(KEY, signing_now()), ("127.0.0.1", port))
        deadline = time.monotonic() + 3
        while not got and time.monotonic() < deadline:
            time.sleep(0.02)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]  # the real one, not locked out
        # an unsigned frame of an id the dialect does not know (pymavlink skips the signature
        # check for those) from a stranger: dropped, and the stranger does not become a peer
        plain = bytearray(mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(
            mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        ))  # fmt: skip
        plain[7:10] = (42424).to_bytes(3, "little")
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.sendto(bytes(plain), ("127.0.0.1", port))
        stranger.close()
        time.sleep(0.3)
        assert len(got) == 1 and not ep.knows(42)
        assert ep.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), sysid=1)
        data, _ = vehicle.recvfrom(65535)
        stamp = int.from_bytes(data[-12:-6], "little")
        assert abs(stamp - signing_now()) < 5 * 100_000  # the wall clock, not 5 min behind
    finally:
        vehicle.close()
        ep.close()


def test_unsigned_radio_status_on_a_signed_link_changes_no_route() -> None:
    """The spec lets an unsigned RADIO_STATUS through a signed link (a local radio cannot
    sign). A flood of forged ones carrying a flying drone's system id used to move that
    drone's route to the forger, who then swallowed its LAND NOW: now they reach no listener
    and no route, and the drone's commands still go where its signed frames come from."""
    from firmware_rules import signing_now

    (port,) = free_udp_ports(1)
    hub = LinkHub([f"udpin:127.0.0.1:{port}"], heartbeat_hz=0.1)
    hub.endpoints[0].setup_signing(Signing(KEY, signing_now()), link_id=0)
    heard: list[str] = []
    hub.add_listener(lambda m, _airframe: heard.append(m.get_type()))
    hub.start()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in (vehicle, forger):
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.5)
    forged = bytes(
        mavlink.MAVLink_radio_status_message(200, 200, 100, 0, 0, 0, 0).pack(
            mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        )
    )
    try:
        vehicle.sendto(_signed_heartbeat(KEY, signing_now()), ("127.0.0.1", port))
        wait_for("the signed heartbeat", lambda: heard == ["HEARTBEAT"], 5)
        for _ in range(20):
            forger.sendto(forged, ("127.0.0.1", port))
        wait_for("the forged frames counted", lambda: hub.endpoints[0].rx_unsigned == 20, 5)
        assert heard == ["HEARTBEAT"]  # no listener saw them
        cmd = hub.encode("command_long", 1, 1, mavlink.MAV_CMD_NAV_LAND, 0, *[0.0] * 7)
        assert hub.send(cmd, 1)
        data, _ = vehicle.recvfrom(65535)
        assert data[7:10] == mavlink.MAVLINK_MSG_ID_COMMAND_LONG.to_bytes(3, "little")
        with pytest.raises(TimeoutError):
            forger.recvfrom(65535)  # the forger hears nothing of it
    finally:
        vehicle.close()
        forger.close()
        hub.close()


def test_links_with_their_own_system_ids_give_distinct_airframes() -> None:
    """A swarm past 254 drones flies on several links, each with system ids 1..254: system 2
    on the link with ``?id_offset=1000`` is airframe 1002, heard, commanded and given its table
    as such, and never mistaken for system 2 of the first link."""
    outs = free_udp_ports(2)
    swarms = [
        Swarm(
            vehicles=2, home=home, base_port=free_block(20), speedup=10.0,
            out=[f"127.0.0.1:{port}"],
        ).start()
        for home, port in (("40.0,-74.0", outs[0]), ("40.01,-74.0", outs[1]))
    ]  # fmt: skip
    hub = LinkHub(
        [f"udpin:127.0.0.1:{outs[0]}", f"udpin:127.0.0.1:{outs[1]}?id_offset=1000"]
    ).start()
    fleet = Fleet(lost_after_s=60.0)
    hub.add_listener(fleet.handle)
    rates = TelemetryRates(hub=hub, fleet=fleet, streams=STATUS_STREAMS)
    try:
        ids = (1, 2, 1001, 1002)

        def positions() -> bool:
            rates.tick()  # SET_MESSAGE_INTERVAL to each airframe id: translated on the way out
            return all((fleet.get(s) or Airframe(s, 0.0)).lat not in (None, 0.0) for s in ids)

        wait_for("positions (a GPS fix) from all four airframes", positions, 20.0)
        assert sorted(fleet.airframes) == list(ids) and hub.systems() == list(ids)
        lat = {s: fleet.airframes[s].lat or 0.0 for s in ids}
        assert lat[1001] - lat[1] > 0.009 and lat[1002] - lat[2] > 0.009  # the second site
        items = [Item(seq=i, lat=40.01 + i * 1e-5, lon=-74.0, alt=30.0 + i) for i in range(6)]
        push_and_verify(hub, 1002, 1, items, home_replaced=True)
        assert [b.key() for b in download(hub, 1002, 1)[1:]] == [i.key() for i in items[1:]]
        assert len(download(hub, 2, 1)) <= 1  # system 2 of the first link: nothing uploaded
        assert command_long(hub, 1001, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,)) == 0
    finally:
        hub.close()
        for s in swarms:
            s.stop()


def test_link_offsets_that_would_share_airframe_ids_are_refused() -> None:
    with pytest.raises(ConfigError, match="same airframe ids"):
        LinkHub(["memory:a", "memory:b?id_offset=100"])
    with pytest.raises(ConfigError, match="the link options are"):
        LinkHub(["memory:a?offset=1000"])
