"""The event bus: typed delivery, in subscription order, a failing subscriber isolated; and the
service's wiring, where every event the parts publish is heard."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from ocu.bus import (
    AgentSaid,
    AirframeLost,
    Bus,
    PlanChanged,
    PositionHeard,
    Rebound,
    WaypointReached,
)
from ocu.config import load_mission
from ocu.fleet.airframe import Airframe

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "example.toml"


def test_each_event_reaches_only_its_subscribers_in_order() -> None:
    bus = Bus()
    heard: list[str] = []
    af = Airframe(sysid=3, first_seen=0.0)
    bus.subscribe(PositionHeard, lambda e: heard.append(f"a{e.airframe.sysid}"))
    bus.subscribe(PositionHeard, lambda e: heard.append(f"b{e.at:g}"))
    bus.subscribe(AirframeLost, lambda e: heard.append("lost"))
    bus.publish(PositionHeard(af, 7.0))
    assert heard == ["a3", "b7"]
    bus.publish(WaypointReached(af, 1, 0.0))  # nobody listens: nothing happens
    assert heard == ["a3", "b7"]


def test_a_failing_subscriber_is_logged_and_the_others_still_hear(
    caplog: pytest.LogCaptureFixture,
) -> None:
    bus = Bus()
    heard: list[str] = []

    def broken(e: AgentSaid) -> None:
        raise RuntimeError("subscriber bug")

    bus.subscribe(AgentSaid, broken)
    bus.subscribe(AgentSaid, lambda e: heard.append(e.text))
    with caplog.at_level(logging.ERROR, logger="ocu.bus"):
        bus.publish(AgentSaid(Airframe(sysid=1, first_seen=0.0), 6, "hello"))  # no raise
    assert heard == ["hello"]
    assert "subscriber bug" in caplog.text


def test_the_service_wiring_hears_every_event(tmp_path: Path) -> None:
    """Every event the fleet, the agent decoder and the plan book publish has a subscriber in
    the running service: a published event nobody hears would be a flow that silently ended."""
    from ocu.service.ocu import OcuService
    from ocu.settings import load_service
    from tests.service.ocu_process import free_udp_port

    settings = load_service(
        None,
        {"db_path": tmp_path / "s.sqlite", "mavlink": [f"udpin:127.0.0.1:{free_udp_port()}"]},
    )
    ocu = OcuService(settings, load_mission(EXAMPLE))
    try:
        for kind in (PositionHeard, AirframeLost, WaypointReached, AgentSaid, PlanChanged, Rebound):
            assert ocu.bus.heard_by(kind) >= 1, kind.__name__
    finally:
        ocu.stop()


def test_a_strict_publish_raises_the_first_failure_after_every_subscriber_heard() -> None:
    bus = Bus()
    heard: list[str] = []

    def broken(e: AgentSaid) -> None:
        raise ValueError("first")

    bus.subscribe(AgentSaid, broken)
    bus.subscribe(AgentSaid, lambda e: heard.append(e.text))
    with pytest.raises(ValueError, match="first"):
        bus.publish(AgentSaid(Airframe(sysid=1, first_seen=0.0), 6, "x"), strict=True)
    assert heard == ["x"]


def test_a_plan_change_whose_follower_fails_is_not_answered_ok(tmp_path: Path) -> None:
    """The plan book publishes strictly: an edit the safety watch (say) could not follow
    reaches the caller as an error, not as a silent success."""
    from ocu.service.events import EventLog
    from ocu.service.planbook import PlanBook
    from ocu.store import Database

    db = Database(tmp_path / "p.sqlite")
    bus = Bus()
    book = PlanBook(db, EventLog(db), load_mission(EXAMPLE), bus=bus)

    def follower(e: PlanChanged) -> None:
        raise RuntimeError("the monitor could not replan")

    bus.subscribe(PlanChanged, follower)
    plan = book.mission.plan
    lat, lon = (float(x) for x in plan.frame.to_geodetic([*(plan.cells[0].xy[1] * 0.99), 0.0])[:2])
    with pytest.raises(RuntimeError, match="could not replan"):
        book.move_vertex(cell=0, vertex=1, lat=lat, lon=lon)
    db.close()


def test_the_plan_is_read_while_an_edit_is_being_checked(tmp_path: Path) -> None:
    """The API's event loop reads the plan (health, the plan and its GeoJSON): a read must not
    wait for the plan lock an edit holds while its certificate is checked."""
    import threading

    from ocu.service.events import EventLog
    from ocu.service.planbook import PlanBook
    from ocu.store import Database

    db = Database(tmp_path / "r.sqlite")
    book = PlanBook(db, EventLog(db), load_mission(EXAMPLE), bus=Bus())
    book.cached("plan", lambda: b"{}")
    checking, done = threading.Event(), threading.Event()

    def edit_being_checked() -> None:
        with book._lock:  # what move_vertex holds through check_move
            checking.set()
            done.wait(10.0)

    holder = threading.Thread(target=edit_being_checked)
    holder.start()
    assert checking.wait(10.0)
    read: list[object] = []
    reader = threading.Thread(target=lambda: read.extend([book.mission, book.peek("plan")]))
    reader.start()
    reader.join(5.0)
    blocked = reader.is_alive()
    done.set()
    holder.join()
    reader.join()
    db.close()
    assert not blocked and read[0] is not None and read[1] is not None
