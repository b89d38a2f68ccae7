"""Which drones a recall to every drone (land now, return now, STOP) must reach: real MAVLink
messages into a real fleet, on a simulated clock."""

from __future__ import annotations

from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentState
from ocu.fleet.fleet import Fleet
from ocu.service.bindings import Bindings
from ocu.service.drones import Drones
from ocu.store import Database

AUTOPILOT, AGENT = 1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER


def heartbeat(sysid: int, comp: int, *, armed: bool = False, custom_mode: int = 0) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=comp)
    flags = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    kind = mavlink.MAV_TYPE_QUADROTOR if comp == AUTOPILOT else mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    msg = mavlink.MAVLink_heartbeat_message(
        kind, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, flags, custom_mode, 4, 3
    )
    return bytes(msg.pack(mav))


def test_a_recall_reaches_every_drone_that_may_be_flying(tmp_path: Path) -> None:
    now = [1000.0]
    fleet = Fleet(lost_after_s=3.0, clock=lambda: now[0])
    parser = mavlink.MAVLink(None)

    def hear(data: bytes) -> None:
        msg = parser.parse_char(data)
        assert msg is not None
        fleet.handle(msg)

    drones = Drones(fleet, Bindings(Database(tmp_path / "d.sqlite"), drones=5, configured={}))
    hear(heartbeat(1, AGENT, custom_mode=int(AgentState.FLYING)))  # its agent: flying its cycle
    hear(heartbeat(2, AUTOPILOT, armed=True))  # armed, its agent not heard (a pilot flies it)
    hear(heartbeat(3, AUTOPILOT, armed=False))  # on the ground, no agent
    hear(heartbeat(4, AGENT, custom_mode=int(AgentState.LANDED)))  # landed, its agent says
    fleet.expect([5])  # bound after a restart, not heard since
    assert drones.may_be_flying(4)  # before the sweep calls it lost, too
    now[0] += 10.0
    fleet.sweep()
    assert fleet.airframes[5].lost
    may = [d for d in range(5) if drones.may_be_flying(d)]
    # drone 4 may have gone down while the OCU was away: the recall must report it, not skip it
    assert may == [0, 1, 4], {d: fleet.airframes[d + 1].json() for d in range(5)}
    assert [d for d in range(5) if drones.in_flight(d)] == [0]  # only what its agent said
