"""The journal writes what the autopilots say that the operator must read: real STATUSTEXT
bytes through the fleet and the bus into the event log (a real SQLite file)."""

from __future__ import annotations

from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import AutopilotSaid, Bus
from ocu.fleet.fleet import Fleet
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.journal import KEPT, REPEAT_S, Journal
from ocu.store import Database

M = mavlink


class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _feed(tmp_path: Path) -> tuple[Fleet, EventLog, _Clock, mavlink.MAVLink]:
    db = Database(tmp_path / "ocu.sqlite")
    events = EventLog(db)
    bus, clock = Bus(), _Clock()
    journal = Journal(events, Bindings(db, drones=4, configured={}))  # drone g: airframe g + 1
    bus.subscribe(AutopilotSaid, journal.on_autopilot)
    fleet = Fleet(lost_after_s=5.0, bus=bus, clock=clock)
    enc = mavlink.MAVLink(None, srcSystem=3, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
    quad, apm = M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA
    beat = M.MAVLink_heartbeat_message(quad, apm, 0, 4, 4, 3)
    _send(fleet, enc, beat)
    return fleet, events, clock, enc


def _send(fleet: Fleet, enc: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> None:
    parser = mavlink.MAVLink(None)
    for m in parser.parse_buffer(msg.pack(enc)) or []:
        fleet.handle(m)


def _said(fleet: Fleet, enc: mavlink.MAVLink, severity: int, text: str) -> None:
    _send(fleet, enc, M.MAVLink_statustext_message(severity, text.encode(), 0, 0))


def test_a_fence_breach_is_an_alarm_naming_drone_and_airframe(tmp_path: Path) -> None:
    fleet, events, _, enc = _feed(tmp_path)
    _said(fleet, enc, M.MAV_SEVERITY_NOTICE, "Fence Breached")  # ArduCopter files it a notice
    got = [(e.level, e.kind, e.message, e.drone, e.sysid) for e in events.recent()]
    assert got == [("alarm", "autopilot", "drone 2 (airframe 3) autopilot: Fence Breached", 2, 3)]


def test_warnings_are_written_once_per_repeat_and_chatter_not_at_all(tmp_path: Path) -> None:
    fleet, events, clock, enc = _feed(tmp_path)
    _said(fleet, enc, M.MAV_SEVERITY_INFO, "Arming motors")
    _said(fleet, enc, M.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
    assert events.recent() == []
    for _ in range(3):  # ArduCopter repeats a failing pre-arm check
        _said(fleet, enc, M.MAV_SEVERITY_CRITICAL, "PreArm: vehicle outside fence")
        clock.t += 1.0
    _said(fleet, enc, M.MAV_SEVERITY_WARNING, "GCS Failsafe")
    clock.t += REPEAT_S
    _said(fleet, enc, M.MAV_SEVERITY_CRITICAL, "PreArm: vehicle outside fence")
    got = [(e.level, e.message.split(": ", 1)[1]) for e in reversed(events.recent())]
    assert got == [
        ("alarm", "PreArm: vehicle outside fence"),
        ("alarm", "GCS Failsafe"),
        ("alarm", "PreArm: vehicle outside fence"),
    ]


def test_texts_with_figures_in_them_do_not_grow_the_memory_without_end(tmp_path: Path) -> None:
    """Battery warnings carry their figures, so no two are alike: a long flight must not keep
    every one it ever saw (the texts older than REPEAT_S are forgotten)."""
    db = Database(tmp_path / "ocu.sqlite")
    journal = Journal(EventLog(db), Bindings(db, drones=4, configured={}))
    from ocu.fleet.airframe import Airframe

    af = Airframe(sysid=3, first_seen=0.0)
    for i in range(3 * KEPT):
        text = f"Battery 1 is low 14.{i % 100:02d}V used {i} mAh"
        journal.on_autopilot(AutopilotSaid(af, M.MAV_SEVERITY_WARNING, text, at=float(i)))
    assert len(journal._written) <= KEPT + 1
    assert len(EventLog(db).recent(limit=5000)) == 3 * KEPT  # each one written, once
