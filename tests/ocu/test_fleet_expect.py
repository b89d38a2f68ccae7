"""Airframes the OCU expects (bound to drones) but never hears are reported lost."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.fleet.fleet import Fleet


def _heartbeat(sysid: int) -> mavlink.MAVLink_message:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msg = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4, 3
    )
    return mav.decode(bytearray(msg.pack(mav)))


def test_an_expected_airframe_never_heard_is_lost_after_the_timeout() -> None:
    now = [1000.0]
    fleet = Fleet(lost_after_s=3.0, clock=lambda: now[0])
    fleet.expect([1, 2])
    fleet.handle(_heartbeat(1))
    now[0] += 2.0
    assert fleet.sweep() == [] and fleet.get(2) is None  # not yet: within the timeout
    fleet.handle(_heartbeat(1))
    now[0] += 1.5
    lost = fleet.sweep()
    assert [af.sysid for af in lost] == [2] and lost[0].lost
    assert not fleet.get(1).lost  # type: ignore[union-attr]  # heard: fine
    assert fleet.sweep() == []  # reported once
    fleet.handle(_heartbeat(2))  # it turns up after all: no longer lost
    fleet.sweep()
    assert not fleet.get(2).lost  # type: ignore[union-attr]


def test_expecting_a_heard_airframe_changes_nothing() -> None:
    now = [50.0]
    fleet = Fleet(lost_after_s=3.0, clock=lambda: now[0])
    fleet.handle(_heartbeat(7))
    fleet.expect([7])
    now[0] += 1.0
    assert fleet.sweep() == [] and not fleet.get(7).lost  # type: ignore[union-attr]
