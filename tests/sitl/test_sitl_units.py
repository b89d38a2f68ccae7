"""Unit tests of the pure parts: battery, routing, faults, config, framing (physics: see
test_sitl_physics.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sitl import ConfigError, ControlError, build_vehicle_configs, load_config_file
from sitl._battery import Batteries
from sitl._faults import FaultInjector, LinkFaults
from sitl._link import split_frames
from sitl._router import Router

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
