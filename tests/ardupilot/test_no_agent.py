"""A drone whose onboard agent is not running: the OCU sends it no agent traffic. ArduCopter
carries out messages for a component it has never heard (its routing rule), so the OCU's
land-now used to make the autopilot LAND, a table upload replaced the autopilot's own mission,
and launch (MISSION_START) switched it to AUTO — while the OCU reported "did not acknowledge"."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from ocu.config import load_mission
from ocu.link.hub import LinkHub
from ocu.link.mission import download
from ocu.planning.plan import build_plan
from tests.ardupilot.ap_stack import Stack, ocu_on
from tests.ardupilot.conftest import arducopters

TRIO = Path(__file__).resolve().parents[2] / "configs" / "trio.toml"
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
        result = r.json()["results"]["0"]
        assert result.startswith("failed") and "never heard" in result, (path, result)
    r = lone.post("/api/commands/launch", {"drones": [0]})
    assert r.status_code == 200, r.text
    lone.wait("the launch to fail", lambda: lone.events("launch_failed"), 30)
    assert "never heard" in lone.events("launch_failed")[-1]["message"]
    time.sleep(1.0)  # what the autopilot would have done takes effect at once: look again
    af = lone.airframe(1)
    assert af is not None and af["mode"] == "STABILIZE" and not af["armed"], af
    hub = LinkHub([lone.instances[0].url(1)], sysid=254).start()  # the agent's port is free
    try:
        deadline = time.monotonic() + 30
        while 1 not in hub.systems() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(download(hub, 1, 1)) <= 1  # its own mission: home at most, nothing uploaded
    finally:
        hub.close()
