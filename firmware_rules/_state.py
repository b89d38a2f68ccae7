"""The agent's states: the ``custom_mode`` of its HEARTBEAT (part of the wire contract)."""

from __future__ import annotations

import enum


class AgentState(enum.IntEnum):
    """What the agent is doing. Values are stable: the OCU decodes them from HEARTBEAT."""

    IDLE = 0  #: on the ground, not launched (never flown since start)
    WAITING_GPS = 1  #: launch accepted; waiting for a 3-D fix, a position and battery data
    ARMING = 2  #: switching to GUIDED (confirmed from HEARTBEAT) and arming
    TAKING_OFF = 3  #: climbing straight up from the pad to L
    FLYING = 4  #: flying its cycle (includes the transit from above the pad to i^1)
    RETURNING = 5  #: flying level at L to above its pad (rule 5, stop, or return-now)
    LANDING = 6  #: landing at its pad (or where it is, after land-now)
    LANDED = 7  #: landed and disarmed after a flight
    OVERRIDE = 8  #: the autopilot left the agent's mode (pilot, failsafe): hands off
    ABORTED = 9  #: a launch step failed (see STATUSTEXT); on the ground

    @property
    def label(self) -> str:
        return self.name.lower()

    @property
    def on_ground(self) -> bool:
        return self in (AgentState.IDLE, AgentState.LANDED, AgentState.ABORTED)

    @property
    def in_flight(self) -> bool:
        """Launched and not yet down: from a launch accepted (waiting for GPS, arming) to the
        landing. This is what "flying" means to the OCU (a drone in flight is not relaunched,
        a new plan waits for it, STOP-all reaches it); see :attr:`airborne` for off the ground."""
        return self in (AgentState.WAITING_GPS, AgentState.ARMING) or self.airborne

    @property
    def airborne(self) -> bool:
        """Off the ground: taking off, flying its cycle, returning or landing."""
        return self in (
            AgentState.TAKING_OFF, AgentState.FLYING, AgentState.RETURNING, AgentState.LANDING,
        )  # fmt: skip
