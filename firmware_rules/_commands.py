"""Commands the OCU sends to compid 191 (COMMAND_LONG or COMMAND_INT), and their ACKs.

======================================  =================================================
command                                 meaning
======================================  =================================================
``MAV_CMD_MISSION_START`` (300)         launch: GPS, GUIDED, arm, take off, fly the cycle
``MAV_CMD_DO_LAND_START`` (189)         stop (the paper's STOP): at its next pass of i^1
                                        fly home to its pad and land
``MAV_CMD_NAV_RETURN_TO_LAUNCH`` (20)   return now: leave the leg, fly straight to above
                                        its pad at L, land (emergency: not deconflicted)
``MAV_CMD_NAV_LAND`` (21)               land now, where it is (emergency)
``MAV_CMD_REQUEST_MESSAGE`` (512)       param1 = 0 (HEARTBEAT) or 42 (MISSION_CURRENT):
                                        send the whole state report now
======================================  =================================================

Every command is answered with one COMMAND_ACK to its sender, result:

- ``ACCEPTED``: done or started (progress shows in the state report). Commands are
  idempotent, so a GCS retry after a lost ACK is answered ACCEPTED again: launch while
  launching or flying (it also cancels a pending stop), stop while returning, land-now while
  landing or on the ground;
- ``DENIED``: cannot be done in this configuration, reason in a STATUSTEXT (launch without
  parameters or a fitting table, or with too little battery; return-now on the ground; an
  unknown message id for REQUEST_MESSAGE);
- ``TEMPORARILY_REJECTED``: not now (launch while returning or landing; stop or launch while
  the autopilot is out of the agent's hands; return-now while landing);
- ``UNSUPPORTED``: any other command.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
LAUNCH = M.MAV_CMD_MISSION_START
STOP = M.MAV_CMD_DO_LAND_START
RETURN_NOW = M.MAV_CMD_NAV_RETURN_TO_LAUNCH
LAND_NOW = M.MAV_CMD_NAV_LAND
REQUEST_MESSAGE = M.MAV_CMD_REQUEST_MESSAGE
REPORT_IDS = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_MISSION_CURRENT})

Action = Callable[[float], tuple[int, str]]


def dispatch(
    command: int,
    param1: float,
    now: float,
    actions: dict[int, Action],
    send_report: Callable[[], None],
) -> tuple[int, str]:
    """(MAV_RESULT, reason) for one command; ``actions`` maps command ids to flight actions."""
    if command == REQUEST_MESSAGE:
        if int(param1) in REPORT_IDS:
            send_report()
            return int(M.MAV_RESULT_ACCEPTED), "report"
        return int(M.MAV_RESULT_DENIED), f"message {int(param1)} is not served by the agent"
    action = actions.get(command)
    if action is None:
        return int(M.MAV_RESULT_UNSUPPORTED), ""
    result, reason = action(now)
    return int(result), reason


def ack(msg: mavlink.MAVLink_message, result: int) -> mavlink.MAVLink_message:
    """The COMMAND_ACK for ``msg``, addressed to its sender."""
    return M.MAVLink_command_ack_message(
        int(msg.command), result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )
