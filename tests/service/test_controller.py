"""Algorithm 1 bookkeeping in a real OcuService (real SQLite file, real sockets, no drones):
schedules survive restarts but never a STOP, holds, new plans, replacement rules, event paging."""

from __future__ import annotations

import hashlib
import itertools
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from firmware_rules import AgentState
from ocu.config import MissionConfig, load_mission
from ocu.errors import Conflict
from ocu.fleet.airframe import Airframe
from ocu.preflight.check import Verdict
from ocu.service.ocu import OcuService
from ocu.settings import load_service
from ocu.store import Database
from tests.service.ocu_process import free_udp_port

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


def _service(db: Path) -> OcuService:
    settings = load_service(
        None, {"db_path": db, "mavlink": [f"udpin:127.0.0.1:{free_udp_port()}"]}
    )
    return OcuService(settings, load_mission(EXAMPLE))  # not started: no ticks, no threads


def _agents_heard(ocu: OcuService, *sysids: int, fix: bool = True) -> None:
    """Airframes whose autopilot and agent were just heard (as the fleet records them), each
    standing on the pad of the drone it is bound to with a 3-D fix (``fix``), its preflight
    passed and no fence to upload (no autopilot answers parameter reads or the fence protocol
    here; tests/service/test_preflight.py, tests/service/test_fence_upload.py and
    tests/ardupilot/test_preflight.py and test_fence.py fly both)."""
    ocu.queue.fences = None
    now = time.time()
    pads = ocu.planbook.mission.plan.pads_geodetic()
    for s in sysids:
        af = Airframe(sysid=s, first_seen=now, last_seen=now)
        af.agent.last_seen = now
        drone = ocu.bindings.drone_of(s)
        if fix and drone is not None:
            af.lat, af.lon, af.alt_rel_m = float(pads[drone, 0]), float(pads[drone, 1]), 0.0
            af.gps_fix = 3
        ocu.fleet.airframes[s] = af
        ocu.preflight.verdicts[s] = Verdict(s, "passed", now)


@pytest.fixture
def db_path(tmp_path: Path) -> Iterator[Path]:
    yield tmp_path / "state.sqlite"


def _pending(db: Path) -> list[int]:
    d = Database(db)
    try:
        return sorted(
            c.drone
            for c in d.commands(kind="launch_scheduled")
            if c.status == "pending" and c.drone is not None
        )
    finally:
        d.close()


def test_schedule_survives_a_restart_with_its_spacing(db_path: Path) -> None:
    ocu = _service(db_path)
    scheduled = {s.drone: s.due for s in ocu.operator.launch()}
    assert sorted(scheduled) == [0, 1, 2, 3]
    ocu.stop()
    time.sleep(0.3)
    again = _service(db_path)
    try:
        resumed = {d: s.due for d, s in again.queue.pending.items()}
        assert sorted(resumed) == [0, 1, 2, 3]
        gaps = sorted(resumed.values())
        want = sorted(scheduled.values())
        assert [b - a for a, b in itertools.pairwise(gaps)] == pytest.approx(
            [b - a for a, b in itertools.pairwise(want)], abs=2e-3
        )  # spacing kept
        assert min(gaps) >= min(want) - 1e-3  # shifted by the downtime, never earlier
        # asking again launches nothing twice
        assert again.operator.launch() == []
    finally:
        again.stop()


def test_stop_cancels_the_schedule_for_good(db_path: Path) -> None:
    ocu = _service(db_path)
    ocu.operator.launch()
    ocu.operator.stop()
    assert _pending(db_path) == []
    ocu.stop()
    again = _service(db_path)
    try:
        assert again.queue.stopping
        assert again.queue.pending == {}
        again.queue.tick()  # nothing due while stopping
        assert again.queue.launching == set()
        # launching one drone does not end the STOP of the others
        again.operator.launch([2])
        assert again.queue.stopping and sorted(again.queue.pending) == [2]
    finally:
        again.stop()


def test_new_plan_rebinds_every_drone(db_path: Path) -> None:
    ocu = _service(db_path)
    try:
        ocu.operator.launch()
        cfg = MissionConfig.model_validate({**ocu.planbook.config_json(), "k": 5, "n": 15})
        ocu.new_plan(cfg)
        assert _pending(db_path) == []
        drones = ocu.drones_json()["drones"]
        assert [d["drone"] for d in drones] == [0, 1, 2, 3, 4]
        assert [d["sysid"] for d in drones] == [1, 2, 3, 4, 5]
        assert sorted(s.drone for s in ocu.operator.launch([4])) == [4]
    finally:
        ocu.stop()


def test_new_plan_refused_while_a_lost_drone_was_flying(db_path: Path) -> None:
    ocu = _service(db_path)
    try:
        af = Airframe(sysid=3, first_seen=time.time(), last_seen=time.time() - 60, lost=True)
        af.agent.state = AgentState.FLYING
        ocu.fleet.airframes[3] = af
        cfg = MissionConfig.model_validate({**ocu.planbook.config_json(), "k": 3, "n": 6})
        with pytest.raises(Exception, match="were when last heard"):
            ocu.new_plan(cfg)
    finally:
        ocu.stop()


def test_replace_refuses_while_the_old_airframe_flies(db_path: Path) -> None:
    ocu = _service(db_path)
    try:
        now = time.time()
        old = Airframe(sysid=2, first_seen=now, last_seen=now)
        old.agent.state = AgentState.FLYING
        spare = Airframe(sysid=5, first_seen=now, last_seen=now)
        spare.agent.state = AgentState.IDLE
        ocu.fleet.airframes.update({2: old, 5: spare})
        with pytest.raises(Conflict, match="still flying"):
            ocu.operator.replace(1, 5)
        with pytest.raises(Conflict, match="already flies drone 0"):
            ocu.operator.replace(1, 1)
        old.lost = True  # now it is gone: the spare takes drone 1's ID ...
        with pytest.raises(
            Conflict, match="no position with a 3-D GPS fix yet"
        ):  # ... once it knows where it is
            ocu.operator.replace(1, 5)
        pad = ocu.planbook.mission.plan.pads_geodetic()[1]
        spare.lat, spare.lon, spare.alt_rel_m = float(pad[0]) + 1e-5, float(pad[1]), 0.0
        with pytest.raises(
            Conflict, match="no position with a 3-D GPS fix yet"
        ):  # a position, but no 3-D fix
            ocu.operator.replace(1, 5)
        spare.gps_fix = 3
        ocu.operator.replace(1, 5)
        assert ocu.bindings.as_dict()[1] == 5
        assert sorted(ocu.queue.pending) == [1]
    finally:
        ocu.stop()


def test_event_paging_returns_the_next_events(db_path: Path) -> None:
    d = Database(db_path)
    try:
        ids = [d.add_event("info", "x", f"e{i}").id for i in range(12)]
        assert [e.id for e in d.events(after=ids[2], limit=3)] == ids[3:6]
        assert [e.id for e in d.events(limit=3)] == ids[-3:]
    finally:
        d.close()


def test_signing_key_rules_match_sitl(tmp_path: Path) -> None:
    key = tmp_path / "key"
    for content, want in (
        (bytes(range(32)).hex().encode() + b"\n", bytes(range(32))),
        (b"x" * 32, hashlib.sha256(b"x" * 32).digest()),
        (b"correct horse\n", hashlib.sha256(b"correct horse").digest()),
    ):
        key.write_bytes(content)
        assert load_service(None, {"signing_key_file": key}).signing_key() == want


def test_conflicting_launches_never_overlap(tmp_path: Path) -> None:
    """Site pads 2 m apart: launch legs conflict, so two drones launched 'now' go one by one."""
    settings = load_service(
        None, {"db_path": tmp_path / "s.sqlite", "mavlink": [f"udpin:127.0.0.1:{free_udp_port()}"]}
    )
    mission = load_mission(
        EXAMPLE, {"pads.layout": "site", "pads.spacing_m": 2.0, "pads.altitude_m": 0.0}
    )
    ocu = OcuService(settings, mission)
    try:
        conflicts = ocu.planbook.mission.clearance.access_conflicts()
        a, b = conflicts[0]
        _agents_heard(ocu, a + 1, b + 1)
        ocu.queue.schedule(a, time.time(), "test")
        ocu.queue.schedule(b, time.time(), "test")
        ocu.queue.tick()
        launching = ocu.queue.launching | {d for d in (a, b) if d not in ocu.queue.pending}
        assert len(launching & {a, b}) == 1  # one goes, the other waits its turn
        waiting = ({a, b} - launching).pop()
        assert ocu.queue.pending[waiting].due > time.time()
    finally:
        ocu.stop()


def test_a_launch_that_crashes_is_reported_not_left_pending(
    db_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A bug in the launch path (here: a TypeError from the preparation, as the MAVLink 1
    codec once raised on tcp links) fails the launch row and raises an alarm; the thread pool
    used to swallow it and leave the row pending forever."""
    ocu = _service(db_path)

    def broken(drone: int) -> float:
        raise TypeError("mission_item_int_encode() takes 15 positional arguments but 16 were given")

    monkeypatch.setattr(ocu.agents, "prepare", broken)
    _agents_heard(ocu, 1)
    try:
        ocu.operator.launch([0])
        ocu.queue.tick()

        detail = _launch_failure(ocu, 0)
        assert "internal error TypeError" in detail
        alarms = [e for e in ocu.db.events(limit=50) if e.kind == "launch_failed"]
        assert alarms and alarms[0].level == "alarm" and "TypeError" in alarms[0].message
        assert 0 not in ocu.queue.launching  # it may be launched again
    finally:
        ocu.stop()


def test_a_launch_waits_for_an_agent_not_heard_yet(db_path: Path) -> None:
    """Agents start after their autopilots: a launch due before drone 0's agent is heard waits
    for it (said once) instead of failing, and goes as soon as it is heard."""
    ocu = _service(db_path)
    try:
        ocu.operator.launch([0])
        ocu.queue.tick()
        assert 0 in ocu.queue.pending and 0 not in ocu.queue.launching
        waits = [e for e in ocu.db.events(limit=20) if e.kind == "launch_waits"]
        assert len(waits) == 1 and "is not heard" in waits[0].message
        ocu.queue.tick()
        assert len([e for e in ocu.db.events(limit=20) if e.kind == "launch_waits"]) == 1
        _agents_heard(ocu, 1)
        _due_now(ocu, 0)
        ocu.queue.tick()
        assert 0 in ocu.queue.launching or 0 not in ocu.queue.pending
    finally:
        ocu.stop()


def _launch_failure(ocu: OcuService, drone: int) -> str:
    """The reason the launch of ``drone`` failed, once its row says so (20 s at most)."""

    def failed() -> list[str]:
        rows = [c for c in ocu.db.commands(kind="launch_scheduled") if c.drone == drone]
        return [c.detail for c in rows if c.status == "failed"]

    deadline = time.monotonic() + 20
    while not failed() and time.monotonic() < deadline:
        time.sleep(0.05)
    (detail,) = failed()
    return detail


def _due_now(ocu: OcuService, drone: int) -> None:
    """Put a launch the queue re-queued (by half a second) back to due now."""
    s = ocu.queue.pending[drone]
    ocu.queue.pending[drone] = s.__class__(drone, time.time(), s.row)


def test_a_launch_waits_for_the_gps_fix_of_its_airframe(db_path: Path) -> None:
    """The launch path is judged from where the airframe stands: a launch due before its
    3-D fix waits for it (said once), and goes once the fix is there."""
    ocu = _service(db_path)
    try:
        _agents_heard(ocu, 1, fix=False)
        ocu.operator.launch([0])
        ocu.queue.tick()
        ocu.queue.tick()
        assert 0 in ocu.queue.pending and 0 not in ocu.queue.launching
        waits = [e.message for e in ocu.db.events(limit=20) if e.kind == "launch_waits"]
        assert len(waits) == 1 and "GPS fix" in waits[0], waits
        _agents_heard(ocu, 1)
        _due_now(ocu, 0)
        ocu.queue.tick()
        assert 0 in ocu.queue.launching or 0 not in ocu.queue.pending
    finally:
        ocu.stop()


def _landed_at(ocu: OcuService, sysid: int, east_m: float, below: int | None = None) -> None:
    """Airframe ``sysid`` landed (agent state) ``east_m`` east of its drone's pad, or right
    below vertex ``below`` of cell 0."""
    _agents_heard(ocu, sysid)
    af = ocu.fleet.airframes[sysid]
    plan = ocu.planbook.mission.plan
    drone = ocu.bindings.drone_of(sysid)
    assert drone is not None
    at = plan.pads[drone] + [east_m, 0.0, 0.0]
    if below is not None:
        at = np.array([*plan.cells[0].xy[below], 0.0])
    af.lat, af.lon, _ = (float(x) for x in plan.frame.to_geodetic(at))
    af.battery_pct = 100
    af.agent.state = AgentState.LANDED


def test_a_drone_landed_off_its_pad_is_never_relaunched_from_there(db_path: Path) -> None:
    """A forged LAND once put a drone down 280 m from its pad and persistent flying relaunched
    it from there, on no certified path. Now it is held, with one alarm saying where its pad
    is; a drone landed on its pad relaunches as before."""
    ocu = _service(db_path)
    try:
        _landed_at(ocu, 1, east_m=280.0)
        _landed_at(ocu, 2, east_m=0.0)
        ocu.recharge.asked = {0: time.time(), 1: time.time()}  # recharge asked
        for _ in range(3):
            ocu.recharge.tick()
        assert 1 in ocu.queue.pending  # on its pad: relaunches at its phase
        assert 0 not in ocu.queue.pending and 0 in ocu.queue.held
        alarms = [e for e in ocu.db.events(limit=50) if e.kind == "landed_off_pad"]
        assert len(alarms) == 1 and alarms[0].level == "alarm" and alarms[0].drone == 0
        assert "280 m from its pad" in alarms[0].message and "lat " in alarms[0].message
    finally:
        ocu.stop()


def test_a_launch_from_off_its_pad_is_refused_saying_where_the_pad_is(db_path: Path) -> None:
    """The operator may launch a held drone again, but a launch from a place whose path up and
    over to its first waypoint is not certified fails, and says why."""
    ocu = _service(db_path)
    try:
        _landed_at(ocu, 1, east_m=0.0, below=3)  # its climb meets vertex 3's legs
        ocu.operator.launch([0])
        ocu.queue.tick()

        detail = _launch_failure(ocu, 0)
        assert (
            "not launched from where it stands" in detail and "Carry it to drone 0's pad" in detail
        )
    finally:
        ocu.stop()


def test_a_new_plan_sent_while_another_is_checked_is_refused_at_once(db_path: Path) -> None:
    """Checks cannot stack up (each takes up to about a second of CPU at the largest k)."""
    ocu = _service(db_path)
    try:
        mission = load_mission(EXAMPLE, {"k": 3, "n": 6})
        assert ocu.planbook._checking.acquire(blocking=False)  # one is being checked
        try:
            with pytest.raises(Conflict, match="another new plan is being checked"):
                ocu.planbook.replace_plan(mission)
        finally:
            ocu.planbook._checking.release()
        assert ocu.planbook.replace_plan(mission).plan.drones == 3
    finally:
        ocu.stop()


def test_recovered_is_said_even_when_an_agent_reports_a_state_this_ocu_does_not_know(
    db_path: Path,
) -> None:
    """After a restart the OCU says once when every bound drone is heard again. An agent on
    newer firmware may report a state this OCU has no name for: it was heard all the same."""
    first = _service(db_path)
    first.stop()  # the log now holds a run: the next service is a restart
    ocu = _service(db_path)
    try:
        _agents_heard(ocu, *(s for _, s in ocu.bindings.items()))
        for af in ocu.fleet.airframes.values():
            af.position_time = time.time()
            af.agent.state, af.agent.state_code = AgentState.FLYING, int(AgentState.FLYING)
        ocu.fleet.airframes[1].agent.state, ocu.fleet.airframes[1].agent.state_code = None, 42
        ocu.recovery.check()
        (said,) = [e for e in ocu.db.events(limit=20) if e.kind == "recovered"]
        assert said.data is not None and said.data["states"]["0"] == "state_42"
    finally:
        ocu.stop()
