"""The fleet seen as the plan's drones: each drone's airframe and agent state, via the bindings.

One meaning of "flying" for the whole service: a drone is *in flight* from the moment its agent
accepted a launch (waiting for GPS, arming) until it has landed
(:attr:`firmware_rules.AgentState.in_flight`). A drone that is not heard keeps the state it was
last heard in: a lost drone that was in flight still counts as in flight.
"""

from __future__ import annotations

import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import AgentState
from ocu.fleet.airframe import Airframe
from ocu.fleet.fleet import Fleet
from ocu.planning.plan import Plan
from ocu.service.bindings import Bindings

HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT


class Drones:
    def __init__(self, fleet: Fleet, bindings: Bindings) -> None:
        self.fleet, self.bindings = fleet, bindings

    def airframe(self, drone: int) -> Airframe | None:
        return self.fleet.get(self.bindings.sysid_of(drone))

    def state(self, drone: int) -> AgentState | None:
        """The agent state last heard; None if the drone's agent never was."""
        af = self.airframe(drone)
        return af.agent.state if af is not None else None

    def in_flight(self, drone: int) -> bool:
        af = self.airframe(drone)
        return af is not None and af.agent.in_flight

    def may_be_flying(self, drone: int) -> bool:
        """In flight, armed, or heard but with neither its agent's state nor its autopilot's
        heartbeat known yet, or not heard at all since a restart of the OCU (it may have flown
        on while the OCU was down): what a recall to every drone must reach, or report it did
        not."""
        af = self.airframe(drone)
        if af is None:
            return self.fleet.awaits(self.bindings.sysid_of(drone))
        unknown = af.agent.state_code is None and HEARTBEAT not in af.seen
        return af.armed or af.agent.in_flight or unknown

    def flying(self) -> list[int]:
        """Drones in flight, or whose autopilot is armed (a pilot's, say): a new plan waits
        for every one of them."""
        out = []
        for d, sysid in self.bindings.items():
            af = self.fleet.get(sysid)
            if af is not None and (af.armed or af.agent.in_flight):
                out.append(d)
        return out

    def json(self, plan: Plan) -> dict[str, Any]:
        """Every drone of the plan with the airframe flying it, every airframe, the spares."""
        airframes = self.fleet.snapshot()  # each airframe's dict made once, shown twice
        by_sysid = {a["sysid"]: a for a in airframes}
        by_id = []
        for g, sysid in self.bindings.items():
            cell, swarm_id = plan.cell_of(g)
            by_id.append({
                "drone": g, "cell": cell.index, "swarm_id": swarm_id, "sysid": sysid,
                "airframe": by_sysid.get(sysid),
            })  # fmt: skip
        spares = [s for s in by_sysid if self.bindings.drone_of(s) is None]
        return {"at": time.time(), "drones": by_id, "airframes": airframes, "spares": spares}
