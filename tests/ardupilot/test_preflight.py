"""Preflight on real ArduCopter 4.5.5 SITL and on the stand-in, as the OCU's hub does it: the
same factory parameters fail the same rules on both; ``refuse`` changes nothing, ``correct``
sets the profile and a fresh read gives it back; a parameter set by another ground station
afterwards (the autopilot tells every link) makes the verdict stale.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.config import load_mission
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.planning.plan import build_plan
from ocu.preflight.check import Preflight
from ocu.preflight.params import read_params
from ocu.preflight.profile import safe_profile
from ocu.service.events import EventLog
from tests.ardupilot.conftest import Autopilot, ground_station, one_autopilot

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "example.toml"
LAT0, LON0 = 47.3977, 8.5456
#: what factory ArduCopter 4.5.5 fails: RTL on RC loss, RTL while dead reckoning, RTL on a
#: fence breach, an altitude fence at 100 m under the example plan's 110 m legs, and 10 m/s
#: waypoint speed against the plan's 8 (faster, it would drift off the schedule's phase)
FACTORY_FAILS = {
    "FS_THR_ENABLE", "FS_DR_ENABLE", "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX",
    "WPNAV_SPEED",
}  # fmt: skip


@pytest.fixture(params=["arducopter", "stand-in"])
def autopilot(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Autopilot]:
    with one_autopilot(request.param, (LAT0, LON0), tmp_path) as ap:
        yield ap


@pytest.fixture
def ground(autopilot: Autopilot, tmp_path: Path) -> Iterator[tuple[LinkHub, Fleet, EventLog]]:
    with ground_station(autopilot, tmp_path / "pf.sqlite") as g:
        yield g


def _preflight(ground: tuple[LinkHub, Fleet, EventLog], mode: Any) -> Preflight:
    hub, fleet, events = ground
    mission = load_mission(EXAMPLE)
    pf = Preflight(hub=hub, fleet=fleet, events=events, rules=safe_profile(mission),
                   mode=mode, plan=build_plan(mission))  # fmt: skip
    hub.add_listener(pf.on_message)
    return pf


def test_refuse_then_correct_then_a_change_behind_the_ocus_back(
    autopilot: Autopilot, ground: tuple[LinkHub, Fleet, EventLog]
) -> None:
    hub = ground[0]
    refuse = _preflight(ground, "refuse")
    with pytest.raises(Exception, match="FS_THR_ENABLE = 1 "):
        refuse.require(1)
    v = refuse.verdicts[1]
    assert v.state == "refused" and not v.changed
    assert {d["name"] for d in v.differences} == FACTORY_FAILS
    assert read_params(hub, 1, ["FS_THR_ENABLE"])["FS_THR_ENABLE"][0] == 1  # untouched
    refuse.close()

    correct = _preflight(ground, "correct")
    v = correct.require(1)
    assert v.state == "corrected" and {c["name"] for c in v.changed} == FACTORY_FAILS
    back = {n: val for n, (val, _) in read_params(hub, 1, sorted(FACTORY_FAILS)).items()}
    assert back == {"FS_THR_ENABLE": 0, "FS_DR_ENABLE": 1, "FENCE_ENABLE": 1, "FENCE_TYPE": 5,
                    "FENCE_ACTION": 2, "FENCE_ALT_MAX": 120, "WPNAV_SPEED": 800}  # fmt: skip
    assert _preflight(ground, "refuse").require(1).state == "passed"  # a fresh check agrees

    # another ground station sets an RTL failsafe: the autopilot tells every link
    other = mavutil.mavlink_connection(autopilot.other, source_system=250, source_component=190)
    try:
        deadline = time.monotonic() + 30
        while not correct.pending(1):
            assert time.monotonic() < deadline, "the change behind the OCU's back went unseen"
            other.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 1, mavlink.MAV_PARAM_TYPE_INT8)
            time.sleep(0.5)
    finally:
        other.close()
    v = correct.require(1)  # what the next launch asks: checked again, corrected again
    assert v.state == "corrected" and [c["name"] for c in v.changed] == ["FS_GCS_ENABLE"]
    correct.close()
