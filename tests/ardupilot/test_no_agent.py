"""A drone whose onboard agent is not running: the OCU sends it no agent traffic. ArduCopter
carries out messages for a component it has never heard (its routing rule), so the OCU's
land-now used to make the autopilot LAND, a table upload replaced the autopilot's own mission,
and launch (MISSION_START) switched it to AUTO — while the OCU reported "did not acknowledge"."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from ocu.config import load_mission
from ocu.link.command import command_long
from ocu.link.hub import LinkHub
from ocu.link.mission import download
from ocu.planning.plan import build_plan
from tests.ardupilot.ap_stack import Stack, ocu_on
from tests.ardupilot.conftest import TRIO, arducopters

#: the fixture flies longer than one test's default timeout (its waits are bounded)
pytestmark = pytest.mark.timeout(900)
STABILIZE = 0


@pytest.fixture(scope="module")
def lone(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    work = tmp_path_factory.mktemp("ap_no_agent")
    plan = build_plan(load_mission(TRIO))
    pad = plan.pads_geodetic()[0]
    with (
        arducopters([(float(pad[0]), float(pad[1]))], work) as inst,
        ocu_on(inst, plan, TRIO, work) as stack,
    ):
        stack.wait("the OCU to hear the autopilot", lambda: stack.airframe(1), 30)
        yield stack


def test_commands_for_a_silent_agent_are_refused_and_the_autopilot_left_alone(
    lone: Stack,
) -> None:
    for path in ("/api/commands/land-now", "/api/commands/return-now", "/api/commands/stop"):
        r = lone.post(path, {"drones": [0]})
        assert r.status_code == 502, r.text  # not carried out: never a 200
        result = r.json()["results"]["0"]
        assert result.startswith("failed") and "never been heard" in result, (path, result)
    r = lone.post("/api/commands/launch", {"drones": [0]})
    assert r.status_code == 200, r.text
    lone.wait("the launch to fail", lambda: lone.events("launch_failed"), 30)
    assert "never been heard" in lone.events("launch_failed")[-1]["message"]
    time.sleep(1.0)  # what the autopilot would have done takes effect at once: look again
    af = lone.airframe(1)
    assert af is not None and af["mode"] == "STABILIZE" and not af["armed"], af
    hub = LinkHub([lone.instances[0].url(1)], sysid=254).start()  # the agent's port is free
    try:
        lone.wait("the link", lambda: 1 in hub.systems(), 30)
        assert len(download(hub, 1, 1)) <= 1  # its own mission: home at most, nothing uploaded
    finally:
        hub.close()


def test_land_now_for_an_armed_drone_without_its_agent_goes_to_the_autopilot(
    lone: Stack,
) -> None:
    """A drone whose agent died hovers in everyone's way: land-now is the one command the OCU
    then sends to the autopilot itself (NAV_LAND), and it says so."""
    hub = LinkHub([lone.instances[0].url(1)], sysid=254).start()  # a pilot's ground station
    try:
        lone.wait("the link", lambda: 1 in hub.systems(), 30)
        guided = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 0)

        def flying() -> bool:
            for cmd, params in (
                (M.MAV_CMD_DO_SET_MODE, guided),
                (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 10)),
            ):
                if command_long(hub, 1, 1, cmd, tuple(map(float, params))) != 0:
                    return False  # the EKF is not ready yet: try again
            return True

        lone.wait("the drone in the air (the EKF ready first)", flying, 120)
        lone.wait("above 5 m", lambda: (lone.airframe(1) or {}).get("alt_rel_m", 0) > 5.0, 60)
        r = lone.post("/api/commands/land-now", {"drones": [0]})
        assert r.json()["results"]["0"] == "MAV_RESULT_ACCEPTED", r.text
        lone.wait(
            "the autopilot in LAND", lambda: (lone.airframe(1) or {}).get("mode") == "LAND", 30
        )
        said = [e["message"] for e in lone.events("land_now")]
        assert any("its agent is silent" in m for m in said), said
    finally:
        hub.close()
