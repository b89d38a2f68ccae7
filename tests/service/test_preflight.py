"""The preflight gate in the whole service, on an in-memory link: every airframe's failsafe
parameters are read when it appears, set (``correct``) or the launch refused (``refuse``), and
a change made behind the OCU's back is caught before the next launch.

The drones' autopilots hold the stand-in's parameter table with ArduCopter 4.5.5's defaults,
so they fail the profile as a factory ArduCopter does: RTL on RC loss (FS_THR_ENABLE 1), RTL
while dead reckoning (FS_DR_ENABLE 2), the fence off (FENCE_ENABLE 0) with its circle on
(FENCE_TYPE 7), RTL on a fence breach (FENCE_ACTION 1), an altitude fence at 100 m under the
plan's 110 m legs.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.config import MissionConfig, load_mission
from ocu.service.ocu import OcuService
from ocu.settings import load_service
from tests.service.memory_agent import MemoryAir, MemoryDrone
from tests.service.ocu_process import wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"
#: ArduCopter's factory values the safe profile changes (WPNAV_SPEED: its 10 m/s against the
#: plan's 8, which the schedule's phases need)
FACTORY_FAILS = {
    "FS_THR_ENABLE", "FS_DR_ENABLE", "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX",
    "WPNAV_SPEED",
}  # fmt: skip


def _fly(
    tmp_path: Path, mission: MissionConfig, *, silent: bool = False, retry_s: float | None = None
) -> tuple[OcuService, MemoryAir]:
    """The service and its memory drones (``silent``: their autopilots answer no parameter
    request yet)."""
    settings = load_service(None, {"db_path": tmp_path / "m.sqlite", "mavlink": ["memory:air"]})
    ocu = OcuService(settings, mission)
    if retry_s is not None:
        ocu.preflight.retry_s = retry_s
    sky = MemoryAir(ocu.hub.endpoints[0])
    pads = ocu.planbook.mission.plan.pads_geodetic()
    for d, sysid in ocu.bindings.items():
        sky.add(sysid, float(pads[d, 0]), float(pads[d, 1])).params_silent = silent
    ocu.start()
    return ocu, sky


@pytest.fixture
def correcting(tmp_path: Path) -> Iterator[tuple[OcuService, MemoryAir]]:
    ocu, sky = _fly(tmp_path, load_mission(EXAMPLE))
    yield ocu, sky
    ocu.stop()
    sky.close()


@pytest.fixture
def refusing(tmp_path: Path) -> Iterator[tuple[OcuService, MemoryAir]]:
    ocu, sky = _fly(tmp_path, load_mission(EXAMPLE).model_copy(update={"preflight": "refuse"}))
    yield ocu, sky
    ocu.stop()
    sky.close()


def _verdict(ocu: OcuService, sysid: int, *states: str) -> dict[str, Any] | None:
    """The airframe's verdict when it is in one of ``states`` (the page's short form is on
    the airframe; the whole one is the service's)."""
    af = ocu.fleet.get(sysid)
    if af is None or af.preflight is None or af.preflight["state"] not in states:
        return None
    v = ocu.preflight.verdicts.get(sysid)
    return {**v.json(), "note": af.preflight["note"]} if v is not None else None


def test_factory_failsafes_are_set_to_the_profile_and_read_back(
    correcting: tuple[OcuService, MemoryAir],
) -> None:
    ocu, sky = correcting
    for _, sysid in ocu.bindings.items():
        v = wait_for(f"airframe {sysid} corrected", lambda s=sysid: _verdict(ocu, s, "corrected",
                     "refused", "unanswered"), 30.0)  # fmt: skip
        assert v["state"] == "corrected", v
        assert {c["name"] for c in v["changed"]} == FACTORY_FAILS
        held = sky.drones[sysid].autopilot_params
        assert held["FS_THR_ENABLE"] == 0 and held["FS_DR_ENABLE"] == 1
        assert held["FENCE_ACTION"] == 2 and held["FENCE_ALT_MAX"] >= 110 + 2
    ocu.snapshot.refresh()  # the read model is up to 0.25 s old
    doc = json.loads(ocu.snapshot.get("drones"))
    assert all(a["preflight"]["state"] == "corrected" for a in doc["airframes"])
    assert "FS_THR_ENABLE 1 → 0" in doc["airframes"][0]["preflight"]["note"]
    said = [e for e in ocu.db.events(limit=200) if e.kind == "preflight_corrected"]
    assert len(said) == len(list(ocu.bindings.items()))
    assert "FS_THR_ENABLE 1 -> 0" in said[0].message


def test_refuse_mode_changes_nothing_and_a_launch_fails_naming_each_difference(
    refusing: tuple[OcuService, MemoryAir],
) -> None:
    ocu, sky = refusing
    sysid = ocu.bindings.sysid_of(1)
    v = wait_for("the verdict", lambda: _verdict(ocu, sysid, "refused", "corrected"), 30.0)
    assert v["state"] == "refused" and not v["changed"]
    assert {d["name"] for d in v["differences"]} == FACTORY_FAILS
    assert sky.drones[sysid].autopilot_params["FS_THR_ENABLE"] == 1  # untouched
    wait_for("agent heard", lambda: ocu.fleet.get(sysid).agent.state is not None, 30.0)
    ocu.operator.launch([1])
    row = wait_for("the launch to end", lambda: next((
        c for c in ocu.db.commands(kind="launch_scheduled")
        if c.drone == 1 and c.status != "pending"), None), 30.0)  # fmt: skip
    assert row.status == "failed"
    assert "FS_THR_ENABLE = 1 (wants 0" in row.detail and "FENCE_ACTION = 1" in row.detail
    assert mavlink.MAV_CMD_MISSION_START not in sky.drones[sysid].commands
    assert sky.drones[sysid].table is None  # nothing was prepared either


def test_an_unfixable_difference_refuses_even_in_correct_mode(tmp_path: Path) -> None:
    ocu, sky = _fly(tmp_path, load_mission(EXAMPLE))
    try:
        sysid = ocu.bindings.sysid_of(0)
        drone: MemoryDrone = sky.drones[sysid]
        drone.autopilot_params.init("BATT_CAPACITY", 0)  # no battery capacity told
        v = wait_for("the verdict", lambda: _verdict(ocu, sysid, "refused", "corrected"), 30.0)
        assert v["state"] == "refused"
        assert [d["name"] for d in v["differences"]] == ["BATT_CAPACITY"]
        assert {c["name"] for c in v["changed"]} == FACTORY_FAILS  # what it could, it set
    finally:
        ocu.stop()
        sky.close()


def test_a_parameter_changed_after_the_check_is_caught_and_checked_again(
    correcting: tuple[OcuService, MemoryAir],
) -> None:
    ocu, sky = correcting
    sysid = ocu.bindings.sysid_of(2)
    wait_for("corrected", lambda: _verdict(ocu, sysid, "corrected"), 30.0)
    drone = sky.drones[sysid]
    # someone else's ground station sets an RTL failsafe: the autopilot tells every link
    i = drone.autopilot_params.set("FS_GCS_ENABLE", 1)
    assert i is not None
    drone._send(drone.autopilot_params.message(i), autopilot=True)
    wait_for("it said so", lambda: any(
        e.kind == "preflight_stale" and e.sysid == sysid for e in ocu.db.events(limit=50)
    ), 10.0)  # fmt: skip
    wait_for("checked again", lambda: (v := _verdict(ocu, sysid, "corrected")) and [
        c["name"] for c in v["changed"]] == ["FS_GCS_ENABLE"], 30.0)  # fmt: skip
    assert drone.autopilot_params["FS_GCS_ENABLE"] == 0
    v = ocu.preflight.require(sysid)  # what a launch asks: this appearance's verdict
    assert v.state == "corrected"


def test_an_autopilot_that_did_not_answer_is_asked_again_not_refused_for_good(
    tmp_path: Path,
) -> None:
    ocu, sky = _fly(tmp_path, load_mission(EXAMPLE), silent=True, retry_s=1.0)
    try:
        sysid = ocu.bindings.sysid_of(0)
        v = wait_for("no answer", lambda: _verdict(ocu, sysid, "unanswered"), 30.0)
        assert v["note"] == "no parameter read was answered"
        for d in sky.drones.values():
            d.params_silent = False  # the link is back
        v = wait_for("asked again", lambda: _verdict(ocu, sysid, "corrected"), 30.0)
        assert {c["name"] for c in v["changed"]} == FACTORY_FAILS
    finally:
        ocu.stop()
        sky.close()
