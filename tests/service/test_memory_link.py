"""The whole service on an in-memory link: launch, commands and the edit flow, no socket.

The OCU's one MAVLink endpoint is ``memory:air``; the drones are :class:`MemoryDrone` (an
autopilot's telemetry and an agent with the agent's real mission server), so every byte is
real MAVLink 2 through the OCU's real hub, fleet, agent link, launch queue and bus.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.config import load_mission
from ocu.errors import ConfigError
from ocu.link.endpoint import Endpoint
from ocu.planning.waypoint_table import agent_parameters, waypoint_table
from ocu.preflight.fence import fence_items
from ocu.safety.fence import fence_for
from ocu.service.ocu import OcuService
from ocu.settings import load_service
from tests.service.memory_agent import MemoryAir
from tests.service.ocu_process import wait_for

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


@pytest.fixture
def air(tmp_path: Path) -> Iterator[tuple[OcuService, MemoryAir]]:
    settings = load_service(None, {"db_path": tmp_path / "m.sqlite", "mavlink": ["memory:air"]})
    ocu = OcuService(settings, load_mission(EXAMPLE))
    sky = MemoryAir(ocu.hub.endpoints[0])
    pads = ocu.planbook.mission.plan.pads_geodetic()
    for d, sysid in ocu.bindings.items():
        sky.add(sysid, float(pads[d, 0]), float(pads[d, 1]))
    ocu.start()
    try:
        wait_for("every agent heard", lambda: all(
            (af := ocu.fleet.get(s)) is not None and af.agent.state is not None
            for _, s in ocu.bindings.items()
        ), 30.0)  # fmt: skip
        yield ocu, sky
    finally:
        ocu.stop()
        sky.close()


def test_a_launch_gives_the_agent_its_identity_and_table_then_starts_it(
    air: tuple[OcuService, MemoryAir],
) -> None:
    ocu, sky = air
    ocu.operator.launch([2])
    drone = sky.drones[ocu.bindings.sysid_of(2)]
    wait_for("MISSION_START", lambda: mavlink.MAV_CMD_MISSION_START in drone.commands, 30.0)
    plan = ocu.planbook.mission.plan
    assert drone.params == {k: float(v) for k, v in agent_parameters(plan, 2).items()}
    assert drone.table is not None and drone.table.crc == waypoint_table(plan).crc
    # its autopilot holds drone 2's fence, as the OCU built it, read back point by point
    want = [(round(i.lat * 1e7), round(i.lon * 1e7), i.param1)
            for i in fence_items(fence_for(plan, 2))]  # fmt: skip
    assert [(f.x, f.y, f.param1) for f in drone.fence()] == want
    assert ocu.fences.uploaded[ocu.bindings.sysid_of(2)]["drone"] == 2
    wait_for("the drone in flight", lambda: ocu.drones.in_flight(2), 10.0)
    (row,) = [c for c in ocu.db.commands(kind="launch_scheduled") if c.drone == 2]
    assert row.status == "accepted"
    others = [d for s, d in sky.drones.items() if s != ocu.bindings.sysid_of(2)]
    assert all(not d.commands and d.table is None and not d.fence() for d in others)


def test_a_refused_land_now_is_reported_failed(air: tuple[OcuService, MemoryAir]) -> None:
    ocu, sky = air
    drone = sky.drones[ocu.bindings.sysid_of(1)]
    drone.results[mavlink.MAV_CMD_NAV_LAND] = mavlink.MAV_RESULT_DENIED
    results = ocu.operator.land_now([1])
    assert results[1].startswith("failed:") and "DENIED" in results[1]
    assert [e.kind for e in ocu.db.events(limit=20) if e.drone == 1][-1] == "land_now_failed"
    assert ocu.operator.land_now([0]) == {0: "MAV_RESULT_ACCEPTED"}


def test_an_accepted_edit_reaches_every_agent_through_the_bus(
    air: tuple[OcuService, MemoryAir],
) -> None:
    """route -> plan book -> PlanChanged -> the table pusher: no call by hand anywhere."""
    ocu, sky = air
    plan = ocu.planbook.mission.plan
    lat, lon = (float(x) for x in plan.frame.to_geodetic([*(plan.cells[0].xy[1] * 0.99), 0.0])[:2])
    verdict = ocu.planbook.move_vertex(cell=0, vertex=1, lat=lat, lon=lon)
    assert verdict.accepted, verdict.reason
    want = waypoint_table(ocu.planbook.mission.plan).crc
    assert want != waypoint_table(plan).crc
    wait_for("the new table on every agent", lambda: all(
        d.table is not None and d.table.crc == want for d in sky.drones.values()
    ), 30.0)  # fmt: skip
    assert ocu.safety.monitor.plan is ocu.planbook.mission.plan  # the watch replanned too


def test_only_a_memory_endpoint_takes_a_peer_or_bytes_by_hand() -> None:
    ep = Endpoint("udpin:127.0.0.1:0", source_system=255, source_component=190,
                  handler=lambda m, e: None)  # fmt: skip
    try:
        with pytest.raises(ConfigError, match="only a memory: endpoint"):
            ep.attach(lambda b: None)
        with pytest.raises(ConfigError, match="only a memory: endpoint"):
            ep.receive(b"")
    finally:
        ep.close()


def test_the_answer_to_a_replacement_is_never_followed_by_a_stale_read(
    air: tuple[OcuService, MemoryAir],
) -> None:
    """/api/drones is served from a snapshot; a rebinding remakes it before replace returns."""
    ocu, sky = air
    pad = ocu.planbook.mission.plan.pads_geodetic()[1]
    sky.add(9, float(pad[0]), float(pad[1]))  # the spare, on drone 1's pad
    wait_for("the spare heard", lambda: (af := ocu.fleet.get(9)) and af.position_time, 10.0)
    ocu.operator.replace(1, 9)
    drones = json.loads(ocu.snapshot.get("drones"))
    (one,) = [d for d in drones["drones"] if d["drone"] == 1]
    assert one["sysid"] == 9 and one["airframe"]["sysid"] == 9
    assert 2 in drones["spares"] and 9 not in drones["spares"]


def test_two_links_with_the_same_system_ids_fly_as_four_airframes(tmp_path: Path) -> None:
    """A swarm past 254 drones: two radios, each with systems 1 and 2; the second link's
    ``?id_offset=1000`` makes them airframes 1001 and 1002. The launch of the drone on 1002
    gives its identity, table and MISSION_START to system 2 of the second link only; system 2
    of the first link hears nothing meant for it."""
    settings = load_service(None, {
        "db_path": tmp_path / "two.sqlite", "mavlink": ["memory:a", "memory:b?id_offset=1000"],
        "airframes": {0: 1, 1: 2, 2: 1001, 3: 1002},
    })  # fmt: skip
    ocu = OcuService(settings, load_mission(EXAMPLE))
    skies = [MemoryAir(ep) for ep in ocu.hub.endpoints]
    pads = ocu.planbook.mission.plan.pads_geodetic()
    for d, airframe in ocu.bindings.items():
        sky, sysid = skies[airframe // 1000], airframe % 1000
        sky.add(sysid, float(pads[d, 0]), float(pads[d, 1]))
    ocu.start()
    try:
        wait_for("four airframes, every agent heard", lambda: sorted(
            s for s, af in ocu.fleet.airframes.items() if af.agent.state is not None
        ) == [1, 2, 1001, 1002], 30.0)  # fmt: skip
        ocu.operator.launch([3])
        far, near = skies[1].drones[2], skies[0].drones[2]
        wait_for(
            "MISSION_START on link b", lambda: mavlink.MAV_CMD_MISSION_START in far.commands, 30
        )
        plan = ocu.planbook.mission.plan
        assert far.params == {k: float(v) for k, v in agent_parameters(plan, 3).items()}
        assert far.table is not None and far.table.crc == waypoint_table(plan).crc
        assert not near.commands and near.table is None and not near.params
        assert ocu.operator.land_now([2]) == {2: "MAV_RESULT_ACCEPTED"}
        assert skies[1].drones[1].commands == [mavlink.MAV_CMD_NAV_LAND]
        assert not skies[0].drones[1].commands
        ocu.snapshot.refresh()
        doc = json.loads(ocu.snapshot.get("drones"))
        assert [d["sysid"] for d in doc["drones"]] == [1, 2, 1001, 1002]
        assert doc["drones"][3]["airframe"]["agent"]["state"] != "unknown"
    finally:
        ocu.stop()
        for sky in skies:
            sky.close()


def test_drones_bound_to_airframes_no_link_carries_are_refused_at_start(tmp_path: Path) -> None:
    settings = load_service(None, {
        "db_path": tmp_path / "no.sqlite", "mavlink": ["memory:a", "memory:b?id_offset=1000"],
        "airframes": {2: 1300, 3: 300},
    })  # fmt: skip
    with pytest.raises(
        ConfigError, match=r"2 drones .*drone 2 -> 1300, drone 3 -> 300.*1001\.\.1255"
    ):
        OcuService(settings, load_mission(EXAMPLE))
    one_link = load_service(None, {"db_path": tmp_path / "one.sqlite", "mavlink": ["memory:a"]})
    ocu = OcuService(one_link, load_mission(EXAMPLE))
    try:  # a new plan of 300 drones on one link: drones 255.. would have no airframe
        before = ocu.planbook.plan_id
        with pytest.raises(ConfigError, match=r"45 drones .*drone 255 -> 256"):
            ocu.new_plan(load_mission(EXAMPLE).model_copy(update={"k": 300}))
        assert ocu.planbook.plan_id == before  # refused before anything changed
    finally:
        ocu.stop()
    with pytest.raises(ConfigError, match="leave recharger unset"):
        load_service(None, {"mavlink": ["memory:b?id_offset=1000"], "recharger": "sitl:1.2.3.4:5"})
