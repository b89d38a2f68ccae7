"""Each drone's fence on real ArduCopter 4.5.5 SITL and on the stand-in, through the OCU's own
hub: the fence the OCU builds is taken and reads back exactly; a malformed one is refused and
the old one stays; after the preflight has set the profile, a breach in the air lands the
drone where it is (the chosen action), straight down, and it cannot arm again outside.

The breach is made by giving the flying drone a fence that does not hold it (ArduCopter takes a
fence upload in flight): ArduCopter never flies a GUIDED target out of its fence by itself (it
refuses a destination outside, and its avoidance stops a velocity short of the edge).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.config import load_mission
from ocu.errors import MissionPushError
from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub
from ocu.link.mission import FENCE, download, push_and_verify
from ocu.planning.plan import Plan, build_plan
from ocu.preflight.check import Preflight
from ocu.preflight.fence import Fences, fence_items
from ocu.preflight.profile import safe_profile
from ocu.service.events import EventLog
from tests.ardupilot.conftest import Autopilot, ground_station, one_autopilot
from tests.ardupilot.gcs import Gcs

REPO = Path(__file__).resolve().parents[2]
PLAN: Plan = build_plan(load_mission(REPO / "configs" / "example.toml"))
DRONE = 0
PAD = (float(PLAN.pads_geodetic()[DRONE, 0]), float(PLAN.pads_geodetic()[DRONE, 1]))
M_PER_DEG = 111_320.0


@pytest.fixture(params=["arducopter", "stand-in"])
def autopilot(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Autopilot]:
    with one_autopilot(request.param, PAD, tmp_path) as ap:  # standing on drone 0's pad
        yield ap


@pytest.fixture
def ground(autopilot: Autopilot, tmp_path: Path) -> Iterator[tuple[LinkHub, Fleet, EventLog]]:
    with ground_station(autopilot, tmp_path / "fence.sqlite") as g:
        yield g


def test_the_ocus_fence_is_taken_and_read_back_and_a_bad_one_refused(
    ground: tuple[LinkHub, Fleet, EventLog],
) -> None:
    hub = ground[0]
    fences = Fences(hub=hub, plan=PLAN)
    fence = fences.upload(1, DRONE)  # raises unless every point reads back exactly
    back = download(hub, 1, 1, mission_type=FENCE)
    assert [b.key() for b in back] == [i.key() for i in fence_items(fence)]
    assert fences.json(drones=[])["airframes"]["1"]["drone"] == DRONE

    two = fence_items(fence)[:2]  # a polygon of two points: ArduCopter refuses it whole
    two = [replace(i, param1=2.0) for i in two]
    with pytest.raises(MissionPushError, match=r"fence .*MAV_MISSION_ERROR"):
        push_and_verify(hub, 1, 1, two, mission_type=FENCE)
    again = download(hub, 1, 1, mission_type=FENCE)
    assert [b.key() for b in again] == [i.key() for i in fence_items(fence)]  # the old stays


def _shifted(items: list[Any], metres_north: float) -> list[Any]:
    return [replace(i, lat=i.lat + metres_north / M_PER_DEG) for i in items]


def test_a_breach_lands_the_drone_where_it_is(
    autopilot: Autopilot, ground: tuple[LinkHub, Fleet, EventLog]
) -> None:
    hub, fleet, events = ground
    pf = Preflight(hub=hub, fleet=fleet, events=events, rules=safe_profile(PLAN.config),
                   mode="correct", plan=PLAN)  # fmt: skip
    try:
        assert pf.require(1).state == "corrected"  # FENCE_ENABLE 1, FENCE_TYPE 5, FENCE_ACTION 2
    finally:
        pf.close()
    fences = Fences(hub=hub, plan=PLAN)
    fence = fences.upload(1, DRONE)
    gcs = Gcs(autopilot.other)
    try:
        gcs.take_off(15.0)
        pos = gcs.wait("a position", lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        assert fence.contains(PLAN.frame.to_enu(pos.lat / 1e7, pos.lon / 1e7)[:2])

        # a fence 1 km north: the drone is outside it now
        push_and_verify(hub, 1, 1, _shifted(fence_items(fence), 1000.0), mission_type=FENCE)
        gcs.lands_straight_down()
        assert "Fence Breached" in gcs.texts

        assert gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0
        gcs.wait("the arming refusal", lambda m: m.get_type() == "STATUSTEXT"
                 and "outside fence" in str(m.text), timeout=10)  # fmt: skip
    finally:
        gcs.close()
