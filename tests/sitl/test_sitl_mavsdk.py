"""A third-party MAVLink stack (MAVSDK 4.x, native binding) flies the stub unchanged."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from sitl_helpers import HOME, SitlProcess, fast_config, sitl_process

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402


def _until(pred: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SitlProcess]:
    cfg = fast_config(tmp_path_factory.mktemp("cfg") / "swarm.json")
    args = ["--vehicles", "2", "--home", HOME, "--base-port", "0", "--speedup", "5"]
    with sitl_process(*args, "--config", str(cfg), "--shared-gcs-port", "0", vehicles=2) as p:
        yield p


@pytest.fixture(scope="module")
def systems(sitl: SitlProcess) -> Iterator[dict[int, Any]]:
    cfg = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(cfg)
    try:
        port = sitl.records[0]["shared_gcs_port"]
        assert (
            sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        )

        def both() -> dict[int, Any] | None:
            found = {
                s.get_system_id(): s
                for s in sdk.get_systems()
                if s.has_autopilot() and s.is_connected()
            }
            return found if set(found) == {1, 2} else None

        found = _until(both, 15, "two autopilots")
        for system in found.values():  # ArduCopter streams nothing until asked: ask
            tel = Telemetry(system)
            for set_rate in (tel.set_rate_position, tel.set_rate_home, tel.set_rate_in_air,
                             tel.set_rate_landed_state, tel.set_rate_battery,
                             tel.set_rate_health, tel.set_rate_gps_info):  # fmt: skip
                set_rate(2.0)
        yield found
    finally:
        sdk.destroy()


def test_connect_identify_and_telemetry(systems: dict[int, Any]) -> None:
    system = systems[1]
    assert system.is_connected()
    assert system.autopilot_type() == mavsdk.Autopilot.ARDUPILOT
    tel = Telemetry(system)
    pos = _until(
        lambda: (
            (p := tel.position()) and not math.isnan(p.latitude_deg) and p.latitude_deg != 0 and p
        ),
        15,
        "a position",
    )
    lat, lon, alt = (float(x) for x in HOME.split(","))
    assert abs(pos.latitude_deg - lat) < 1e-3 and abs(pos.longitude_deg - lon) < 1e-3
    assert abs(pos.absolute_altitude_m - alt) < 0.5
    home = _until(lambda: (h := tel.home()) and not math.isnan(h.latitude_deg) and h, 10, "home")
    assert abs(home.latitude_deg - pos.latitude_deg) < 1e-6
    assert tel.in_air() is False and tel.armed() is False
    health = _until(lambda: (h := tel.health()).is_armable and h, 10, "armable")
    assert health.is_global_position_ok and health.is_home_position_ok
    batt = tel.battery()
    assert batt.remaining_percent > 90 and batt.voltage_v > 14


def test_arm_takeoff_goto_land(systems: dict[int, Any]) -> None:
    system = systems[1]
    tel, action = Telemetry(system), Action(system)
    _until(lambda: tel.health().is_armable, 15, "armable")
    action.set_takeoff_altitude(8.0)
    action.arm()
    _until(tel.armed, 5, "armed")
    action.takeoff()
    _until(lambda: tel.in_air() and tel.position().relative_altitude_m > 7.7, 15, "takeoff")
    pos = tel.position()
    target_lat = pos.latitude_deg + 40 / 111_320.0
    target_alt = pos.absolute_altitude_m + 4.0
    action.goto_location(target_lat, pos.longitude_deg, target_alt, 0.0)

    def arrived() -> bool:
        p = tel.position()
        return (
            abs(p.latitude_deg - target_lat) * 111_320 < 0.5
            and abs(p.absolute_altitude_m - target_alt) < 0.3
        )

    _until(arrived, 20, "goto target")
    action.land()
    _until(lambda: not tel.armed(), 30, "landed and disarmed")
    _until(lambda: tel.in_air() is False, 3, "on the ground")
    assert tel.position().relative_altitude_m < 0.2


def test_mission_raw_upload_and_download(systems: dict[int, Any]) -> None:
    system = systems[2]
    tel = Telemetry(system)
    _until(lambda: tel.health().is_home_position_ok, 15, "home")
    h = tel.home()
    lat7, lon7 = round(h.latitude_deg * 1e7), round(h.longitude_deg * 1e7)
    items = [MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, lat7, lon7, float(h.absolute_altitude_m), 0)]
    items.append(MissionItem(1, 3, 22, 0, 1, 0, 0, 0, 0, 0, 0, 10.0, 0))
    for k in range(2, 12):
        items.append(
            MissionItem(k, 3, 16, 0, 1, 1.0, 0, 0, 0, lat7 + 100 * k, lon7 - 50 * k, 10.0 + k, 0)
        )
    mr = MissionRaw(system)
    mr.upload_mission(items)
    got = mr.download_mission()
    assert len(got) == len(items)
    for a, b in zip(items, got, strict=True):
        assert (a.seq, a.frame, a.command, a.x, a.y) == (b.seq, b.frame, b.command, b.x, b.y)
        assert a.z == pytest.approx(b.z, abs=1e-3) and a.param1 == b.param1
