"""A spare launched from where it stands flies the path the OCU measured, inside its fence, and
is judged on that path, across an OCU restart (real sitl, agents and ``ocu serve``).

The defect it guards: the agent flew every launch as a line from its pad. A spare taking off at
the site, hundreds of metres away, chased a reference moving along that line, left its fence
("Fence Breached": LAND) and came down far from any pad, while the OCU raised a corridor alarm
of hundreds of metres against the pad's access leg."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any

import pytest

from ocu.config import load_mission
from ocu.demo import DemoStack
from ocu.planning.plan import build_plan
from ocu.planning.waypoint_table import waypoint_table
from ocu.soak.service import service_for
from tests.service.ocu_process import wait_for
from tests.service.test_demo_e2e import EXAMPLE, Stack

#: slow enough that the spare's transit from the site (~650 m at 8 m/s) outlasts a restart
SPEEDUP = 5.0
DRONE, DEAD, SPARE = 1, 2, 5  #: drone 1's airframe (sysid 2) dies; sysid 5 is the spare


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    work = tmp_path_factory.mktemp("offpad")
    demo = DemoStack(
        mission=load_mission(EXAMPLE), workdir=work, spares=1, speedup=SPEEDUP,
        battery_wh=[400.0],
    ).start()  # fmt: skip
    ocu = service_for(demo, EXAMPLE, work / "ocu.sqlite", lost_after_s=3.0)
    try:
        ocu.start()
        yield Stack(demo, ocu)
    finally:
        ocu.stop()
        demo.stop()


def _spare(stack: Stack) -> dict[str, Any]:
    """The spare as the OCU shows it (nothing yet: an OCU just restarted has not heard it)."""
    found = [a for a in stack.get("/api/drones")["airframes"] if a["sysid"] == SPARE]
    return found[0] if found else {"agent": {}}


def _metres(a: tuple[float, float], b: tuple[float, float]) -> float:
    north = (a[0] - b[0]) * 111_195.0
    east = (a[1] - b[1]) * 111_195.0 * math.cos(math.radians(a[0]))
    return math.hypot(north, east)


def test_a_spare_launched_where_it_stands_flies_its_measured_path_across_a_restart(
    stack: Stack,
) -> None:
    plan = build_plan(load_mission(EXAMPLE))
    table = waypoint_table(plan)
    pad_seq, first_pad = table.pad_seq(DRONE), table.pad_seq(0)
    wait_for("5 airframes", lambda: len(stack.get("/api/drones")["airframes"]) == 5, 20)
    assert stack.control(cmd="kill", sysid=DEAD)["ok"]
    wait_for(
        "drone 1 lost",
        lambda: next(d for d in stack.get("/api/drones")["drones"] if d["drone"] == DRONE)[
            "airframe"
        ]["lost"],
        15,
    )
    stood = _spare(stack)
    site = (stood["lat"], stood["lon"])
    pad = stack.get("/api/plan")["pads"]["positions"][DRONE]
    assert _metres(site, (pad["lat"], pad["lon"])) > 100.0  # the spare is far from the pad

    r = stack.post("/api/commands/replace", {"drone": DRONE, "sysid": SPARE})
    assert r.status_code == 200, r.text
    replaced = [e for e in stack.get("/api/events?limit=1000") if e["kind"] == "replace"]
    assert "from where it stands" in replaced[-1]["message"]

    def on_launch_leg() -> bool:
        a = _spare(stack)["agent"] or {}
        return bool(a.get("state") == "flying" and a.get("leg_from") == pad_seq and a["leg_to"])

    wait_for("the spare on its launch leg from the site", on_launch_leg, 60, period=0.1)
    uploaded = stack.get(f"/api/fence?drone={DRONE}")["airframes"][str(SPARE)]
    assert uploaded["drone"] == DRONE and uploaded["off_pad"] is True  # it holds the site too
    # the OCU dies mid-transit and comes back: it must judge the rest of the way alike
    stack.ocu.kill()
    stack.ocu.start()

    def second_cycle_leg() -> bool:
        a = _spare(stack)
        ag = a["agent"] or {}
        frm = ag.get("leg_from")
        on_cycle = frm is not None and 0 < frm < first_pad and frm != table.low_seq(DRONE)
        return bool(on_cycle and ag.get("state") == "flying" and a.get("mode") == "GUIDED")

    wait_for("the spare flying its cycle as drone 1 (past its first leg)", second_cycle_leg, 90)
    # the restarted OCU still knows which fence the spare's autopilot holds
    assert stack.get(f"/api/fence?drone={DRONE}")["airframes"][str(SPARE)] == uploaded

    events = stack.get("/api/events?limit=1000")
    corridor = [e for e in events if e["kind"] == "corridor" and e["drone"] == DRONE]
    assert corridor == [], corridor  # judged on the path it flew, before and after the restart
    assert not [e for e in events if e["kind"] == "landed_off_pad"]
    texts = [e["message"] for e in events if e["kind"] == "autopilot"]
    assert not [t for t in texts if "Fence Breached" in t], texts

    # the agent's own log: its launch leg began above where it stood, not above the pad
    log = stack.demo.workdir / f"agent_{SPARE}.flight.jsonl"
    legs = [json.loads(line) for line in log.read_text().splitlines() if '"leg"' in line]
    launch = next(e for e in legs if e.get("event") == "leg" and e["kind"] == "launch")
    start = (launch["start"][0], launch["start"][1])
    assert _metres(start, site) < 2.0, (start, site)
    assert _metres(start, (pad["lat"], pad["lon"])) > 100.0
