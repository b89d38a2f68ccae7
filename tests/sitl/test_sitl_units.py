"""Unit tests of the pure parts: battery, routing, faults, config, framing (physics: see
test_sitl_physics.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl import ConfigError, ControlError, VehicleConfig, build_vehicle_configs, load_config_file
from sitl._battery import Batteries
from sitl._config import startup_times
from sitl._faults import FaultInjector, LinkFaults
from sitl._link import split_frames
from sitl._mission_items import MissionItem, stored_item
from sitl._router import Decision, Router
from sitl._streams import STREAM_INDEX, Streams

HOME = (47.0, 8.0, 400.0)


def test_battery_energy_follows_power() -> None:
    b = Batteries(3)
    for i in range(3):
        b.configure(
            i,
            capacity_wh=100,
            cells=4,
            p_hover=200,
            p_cruise=260,
            p_climb=350,
            v_cruise=10,
            v_climb=2.5,
        )
    vel = np.array([[0, 0, 0], [10, 0, 0], [0, 0, 2.5]], dtype=float)
    for _ in range(3600):  # 180 s
        b.step(
            0.05,
            airborne=np.ones(3, bool),
            motors=np.ones(3, bool),
            powered=np.ones(3, bool),
            vel=vel,
            wind=np.zeros((3, 2)),
        )
    used = 100 - b.energy_wh
    assert used[0] == pytest.approx(200 * 180 / 3600, rel=1e-6)  # hover
    assert used[1] == pytest.approx(260 * 180 / 3600, rel=1e-6)  # cruise
    assert used[2] == pytest.approx(350 * 180 / 3600, rel=1e-6)  # climb
    assert b.voltage_of(0) < 4 * 4.2 and b.soc_of(0) == pytest.approx(0.9)
    assert b.consumed_mah[0] == pytest.approx(10 / 15.5 * 1000, rel=0.1)
    b.failed[1] = True
    assert b.empty(1) and b.soc_of(1) == 0.0
    b.energy_wh[2] = 0.0
    b.recharge(2)
    assert b.soc_of(2) == 1.0 and b.consumed_mah[2] == 0.0


def test_a_charger_fills_the_battery_at_its_rate_until_full_or_armed() -> None:
    b = Batteries(2)
    for i in range(2):
        b.configure(
            i, capacity_wh=100, cells=4, p_hover=200, p_cruise=260, p_climb=350, v_cruise=10,
            v_climb=2.5,
        )  # fmt: skip
        b.energy_wh[i] = 20.0
        b.consumed_mah[i] = b.capacity_mah(i) * 0.8
        b.recharge(i, seconds=1000.0)  # empty to full in 1000 s: 0.1 Wh/s
    zero = np.zeros((2, 3))
    off, armed = np.zeros(2, dtype=bool), np.array([False, True])
    for _ in range(100):  # 100 s on the charger; vehicle 1 is armed (off the charger) at once
        b.step(1.0, airborne=off, motors=armed, powered=np.ones(2, bool), vel=zero,
               wind=np.zeros((2, 2)))  # fmt: skip
    assert b.energy_wh[0] == pytest.approx(20.0 + 10.0 - 100 * 3.0 / 3600, abs=1e-6)
    assert b.consumed_mah[0] < b.capacity_mah(0) * 0.8
    assert not b.charging(1) and b.energy_wh[1] < 20.0  # armed: no charge, idle draw
    for _ in range(1000):
        b.step(1.0, airborne=off, motors=off, powered=np.ones(2, bool), vel=zero,
               wind=np.zeros((2, 2)))  # fmt: skip
    assert b.energy_wh[0] == pytest.approx(100.0) and b.charging(0)  # held full


def test_a_charged_pack_reads_full_on_its_charge_counter_only_when_its_energy_is_full() -> None:
    """Drawn above nominal volts, a pack used 80 % of its energy but 70 % of its nominal mAh:
    the counter falls in proportion to the energy put back, so the per cent a monitor shows
    (charge against capacity) is 100 exactly when the pack is full, not at 90 % energy."""
    b = Batteries(1)
    b.configure(0, capacity_wh=100, cells=4, p_hover=200, p_cruise=260, p_climb=350,
                v_cruise=10, v_climb=2.5)  # fmt: skip
    b.energy_wh[0] = 20.0
    b.consumed_mah[0] = b.capacity_mah(0) * 0.7
    b.recharge(0, seconds=1000.0)  # 0.1 Wh/s
    zero, off = np.zeros((1, 3)), np.zeros(1, dtype=bool)

    def charge(seconds: int) -> None:
        for _ in range(seconds):
            b.step(1.0, airborne=off, motors=off, powered=off, vel=zero, wind=np.zeros((1, 2)))

    charge(400)  # half the energy drawn put back: half the charge drawn
    assert b.energy_wh[0] == pytest.approx(60.0)
    assert b.consumed_mah[0] == pytest.approx(b.capacity_mah(0) * 0.35)
    charge(300)  # 90 % full: 10 % of the deficit left, on the counter too
    assert b.consumed_mah[0] == pytest.approx(b.capacity_mah(0) * 0.0875)
    charge(200)
    assert b.energy_wh[0] == pytest.approx(100.0) and b.consumed_mah[0] == 0.0


def test_router_follows_ardupilot_rules() -> None:
    r: Router[str] = Router(sysid=1, compid=1)
    r.learn(255, 190, "gcs")
    r.learn(1, 191, "companion")
    r.learn(1, 1, "gcs")  # our own echo teaches nothing
    assert r.decide(1, 1, "gcs").local and not r.decide(1, 1, "gcs").forward
    d = r.decide(1, 191, "gcs")
    assert not d.local and d.forward == ("companion",)
    d = r.decide(-1, -1, "companion")  # broadcast (e.g. HEARTBEAT)
    assert d.local and d.forward == ("gcs",)
    d = r.decide(1, 0, "gcs")
    assert d.local and d.forward == ("companion",)
    d = r.decide(255, 190, "companion")
    assert not d.local and d.forward == ("gcs",)
    assert r.decide(42, 1, "gcs").forward == ()  # unknown system: dropped
    assert not r.decide(42, 1, "gcs").local


def test_router_processes_messages_for_a_component_nobody_has_heard() -> None:
    """ArduPilot: a message for this system that goes to no other link is processed here."""
    r: Router[str] = Router(sysid=1, compid=1)
    r.learn(255, 190, "gcs")
    d = r.decide(1, 191, "gcs")
    assert d.local and d.forward == ()  # 191 never heard: the autopilot handles it
    r.learn(1, 191, "companion")
    assert r.decide(1, 191, "gcs") == Decision(False, ("companion",))  # heard: forwarded
    assert r.decide(1, 191, "companion").local  # heard only on the link it came in on


def test_startup_times_follow_the_gps_fix_and_each_other() -> None:
    c = VehicleConfig(sysid=1, home=HOME)
    assert startup_times(c) == (10.0, 20.0, 41.0)  # ArduCopter 4.5.5 SITL, measured
    assert startup_times(VehicleConfig(sysid=1, home=HOME, ekf_delay=2.0)) == (10.0, 10.0, 10.0)
    fast = VehicleConfig(sysid=1, home=HOME, gps_fix_delay=1, ekf_origin_delay=5, ekf_delay=2)
    assert startup_times(fast) == (1.0, 2.0, 2.0)
    with pytest.raises(ConfigError, match="ekf_delay"):
        VehicleConfig(sysid=1, home=HOME, ekf_delay=-1.0)


def _mi(
    cmd: int, frame: int = 6, p: tuple[float, ...] = (0, 0, 0, 0), mission_type: int = 0
) -> MissionItem:
    """An uploaded item at seq 1 (autocontinue 0: it reads back 1)."""
    return MissionItem(
        seq=1, frame=frame, command=cmd, param1=p[0], param2=p[1], param3=p[2], param4=p[3],
        x=473_977_000, y=85_456_000, z=12.0, autocontinue=0, mission_type=mission_type,
    )  # fmt: skip


def test_mission_items_read_back_as_arducopter_stores_them() -> None:
    ok = M.MAV_MISSION_ACCEPTED
    result, wp = stored_item(_mi(16, 6, (2.5, 3, 4, 5)), 0)
    assert result == ok and wp is not None
    assert (wp.frame, wp.param1, wp.param2, wp.param3, wp.param4) == (3, 2.0, 0.0, 0.0, 0.0)
    assert wp.autocontinue == 1
    assert stored_item(_mi(16, 5), 0)[1].frame == 0  # type: ignore[union-attr]
    assert stored_item(_mi(16, 11), 0)[1].frame == 10  # type: ignore[union-attr]
    _, speed = stored_item(_mi(178, 2, (1, 5, -1, 0)), 0)
    assert speed is not None and (speed.frame, speed.x, speed.z, speed.param2) == (0, 0, 0.0, 5)
    _, land = stored_item(_mi(21), 0)
    assert land is not None and land.param4 == 1.0
    _, loiter = stored_item(_mi(19, 6, (5, 2, -3, 4)), 0)
    assert loiter is not None and (loiter.param1, loiter.param3, loiter.param4) == (5, -1, 1)
    assert stored_item(_mi(16, 6, (math.nan, 0, 0, 0)), 0)[0] == M.MAV_MISSION_INVALID_PARAM1
    assert stored_item(_mi(16, 6, (0, 0, 0, math.nan)), 0)[0] == ok  # yaw may be NaN
    assert stored_item(_mi(16, 1), 0)[0] == M.MAV_MISSION_UNSUPPORTED_FRAME
    assert stored_item(_mi(178, 1), 0)[0] == ok  # no location: the frame does not matter
    assert stored_item(_mi(0), 0)[0] == M.MAV_MISSION_INVALID
    assert stored_item(_mi(31000), 0)[0] == M.MAV_MISSION_UNSUPPORTED
    assert stored_item(_mi(16, 6, mission_type=1), 0)[0] == M.MAV_MISSION_INVALID


def test_streams_are_per_link_and_off_until_asked() -> None:
    s = Streams(rows=2, seed=1)
    hb = STREAM_INDEX[M.MAVLINK_MSG_ID_HEARTBEAT]
    gpi = STREAM_INDEX[M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
    sent: set[tuple[int, int]] = set()
    for step in range(1, 60):
        rows, kinds = s.due(step * 0.05)
        sent |= set(zip(rows.tolist(), kinds.tolist(), strict=True))
    assert {k for _, k in sent} == {hb} and {r for r, _ in sent} == {0, 1}
    assert s.set_interval(0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.2, 3.0)
    assert s.interval_of(0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == 0.2
    assert s.interval_of(1, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == math.inf
    rows, kinds = s.due(3.0)
    assert (0, gpi) in set(zip(rows.tolist(), kinds.tolist(), strict=True))
    assert not s.set_interval(0, 9999, 1.0, 3.0)
    assert s.interval_of(0, 9999) is None
    s.set_interval(0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, None, 3.0)  # default: off
    assert s.interval_of(0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == math.inf


def test_fault_injector_rates_and_clear() -> None:
    faults = LinkFaults()
    inj = FaultInjector(faults, seed=1)
    pkt = bytes(range(40))
    assert inj.apply(pkt) == [(0.0, pkt)]
    faults.update(drop=30.0)
    out = [inj.apply(pkt) for _ in range(5000)]
    assert sum(1 for o in out if not o) == pytest.approx(1500, rel=0.1)
    faults.update(drop=0.0, corrupt=100.0)
    ((delay, bad),) = inj.apply(pkt)
    assert delay == 0.0 and bad != pkt and len(bad) == len(pkt)
    assert sum(bin(a ^ b).count("1") for a, b in zip(bad, pkt, strict=True)) == 1
    faults.update(corrupt=0.0, duplicate=100.0, reorder=100.0)
    copies = inj.apply(pkt)
    assert len(copies) == 2 and all(d > 0 for d, _ in copies)
    faults.update(cut=True)
    assert inj.apply(pkt) == []
    faults.clear()
    assert not faults.active
    with pytest.raises(ControlError, match=r"0\.\.100"):
        faults.update(drop=101.0)


def test_split_frames_handles_v1_v2_signed_and_garbage() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as m

    mav = m.MAVLink(None, 1, 1)
    hb = m.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3)
    v2 = hb.pack(mav)
    mav1 = m.MAVLink(None, 1, 1)
    v1 = hb.pack(mav1, force_mavlink1=True)
    signer = m.MAVLink(None, 1, 1)
    signer.signing.secret_key = bytes(32)
    signer.signing.sign_outgoing = True
    signed = hb.pack(signer)
    frames = split_frames(b"\x00junk" + v2 + v1 + signed + v2[:5])
    assert frames == [v2, v1, signed]


def test_config_builds_heterogeneous_vehicles(tmp_path: object) -> None:
    cfg = {
        "defaults": {"speed_h": 8.0, "wind_speed": 3.0},
        "vehicle": [
            {"home": [47.1, 8.1, 410.0], "battery_wh": 50, "signing_key": "secret"},
            {"index": 2, "sysid": 42, "gps_noise_m": 0.7},
        ],
    }
    vs = build_vehicle_configs(vehicles=3, home=HOME, config=cfg)
    assert [v.sysid for v in vs] == [1, 2, 42]
    assert vs[0].home == (47.1, 8.1, 410.0) and vs[0].battery_wh == 50.0
    assert vs[0].signing_key is not None and len(vs[0].signing_key) == 32
    assert all(v.speed_h == 8.0 and v.wind_speed == 3.0 for v in vs)
    assert vs[2].gps_noise_m == 0.7
    # default pads: distinct, a few metres apart, around the given home
    pads = build_vehicle_configs(vehicles=4, home=HOME)
    homes = {v.home for v in pads}
    assert len(homes) == 4
    for v in pads:
        assert abs(v.home[0] - HOME[0]) * 111_320 < 5 and v.home[2] == HOME[2]


@pytest.mark.parametrize(
    ("cfg", "match"),
    [
        ({"vehicle": [{"speed": 3}]}, "unknown key"),
        ({"defaults": {"speed_h": -1}}, "positive"),
        ({"vehicle": [{}, {}, {}, {}]}, "only 3 vehicles"),
        ({"vehicle": [{"home": [91, 0]}]}, "latitude"),
        ({"bogus": 1}, "top-level"),
    ],
)
def test_config_errors(cfg: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        build_vehicle_configs(vehicles=3, home=HOME, config=cfg)


def test_config_files_json_and_toml(tmp_path: object) -> None:
    from pathlib import Path

    d = Path(str(tmp_path))
    (d / "a.json").write_text(json.dumps({"vehicle": [{"battery_wh": 10}]}))
    (d / "b.toml").write_text("[[vehicle]]\nbattery_wh = 10.0\n")
    (d / "bad.toml").write_text("[[vehicle]\n")
    assert load_config_file(d / "a.json") == {"vehicle": [{"battery_wh": 10}]}
    assert load_config_file(d / "b.toml") == {"vehicle": [{"battery_wh": 10.0}]}
    with pytest.raises(ConfigError, match="not valid"):
        load_config_file(d / "bad.toml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_config_file(d / "missing.toml")


def test_signed_channel_stamps_frames_with_the_wall_clock() -> None:
    """A vehicle up for hours must not sign with its boot-time counter: a ground station that
    starts later refuses a new stream more than a minute in the past."""
    import time

    from pymavlink.dialects.v20 import ardupilotmega as m

    from sitl._link import SIGNING_EPOCH, Channel, Endpoint

    ep = Endpoint("127.0.0.1", 0, "test")
    try:
        ch = Channel(
            name="gcs", endpoint=ep, sysid=1, compid=1, link_id=0, signing_key=bytes(range(32)),
            schedule=lambda _d, _f: None, seed=0,
        )  # fmt: skip
        ch.mav.signing.timestamp -= 3600 * 100_000  # as if it booted an hour ago
        frame = ch.encode(m.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3))
        stamp = int.from_bytes(frame[-12:-6], "little")
        now = int((time.time() - SIGNING_EPOCH) * 100_000)
        assert abs(stamp - now) < 5 * 100_000
        again = int.from_bytes(
            ch.encode(m.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3))[-12:-6], "little"
        )
        assert again > stamp  # never twice the same, never back
    finally:
        ep.close()


def test_signed_channel_is_not_locked_out_by_a_forged_future_frame() -> None:
    """The signature is checked before a stream's timestamp is recorded (ArduPilot's order):
    a frame signed with a wrong key and a far-future timestamp must not make the vehicle
    refuse the real ground station's next frames."""
    import time

    from pymavlink.dialects.v20 import ardupilotmega as m

    from sitl._link import SIGNING_EPOCH, Channel, Endpoint

    key = bytes(range(32))
    ep = Endpoint("127.0.0.1", 0, "test")
    got: list[str] = []
    try:
        ch = Channel(
            name="gcs", endpoint=ep, sysid=1, compid=1, link_id=0, signing_key=key,
            schedule=lambda _d, _f: None, seed=0,
        )  # fmt: skip
        ch.deliver = lambda msg, _ch, _frame: got.append(msg.get_type())
        now = int((time.time() - SIGNING_EPOCH) * 100_000)

        def frame(secret: bytes, stamp: int) -> bytes:
            gcs = m.MAVLink(None, srcSystem=255, srcComponent=190)
            gcs.signing.secret_key, gcs.signing.sign_outgoing = secret, True
            gcs.signing.link_id, gcs.signing.timestamp = 0, stamp
            return bytes(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(gcs))

        ch.receive(frame(bytes(32), now + 3600 * 100_000))  # forged: wrong key, an hour ahead
        ch.receive(frame(key, now))  # the real ground station, now
        ch.receive(frame(key, now))  # the same frame again: a replay
        assert got == ["HEARTBEAT"]
    finally:
        ep.close()
