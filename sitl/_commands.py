"""COMMAND_LONG / COMMAND_INT handling: each supported MAV_CMD and its honest MAV_RESULT.

As in ArduPilot, a COMMAND_LONG that carries a location (DO_REPOSITION, DO_SET_HOME) is read
as a COMMAND_INT with latitude/longitude in param5/param6 (degrees) and a relative altitude
(DO_SET_HOME: AMSL). Anything not listed gets MAV_RESULT_UNSUPPORTED. Message intervals are
per link: SET_MESSAGE_INTERVAL changes, and GET_MESSAGE_INTERVAL reports, the link the
command came in on (:mod:`sitl._streams`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._flight import FORCE_MAGIC, Mode
from sitl._telemetry import BUILDERS

if TYPE_CHECKING:
    from sitl._link import Channel
    from sitl._vehicle import Vehicle

M = mavlink
ACCEPTED: int = M.MAV_RESULT_ACCEPTED
FAILED: int = M.MAV_RESULT_FAILED
DENIED: int = M.MAV_RESULT_DENIED
UNSUPPORTED: int = M.MAV_RESULT_UNSUPPORTED
RELATIVE_FRAMES = {3, 6, 10, 11}
ABSOLUTE_FRAMES = {0, 5}


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised. ``x``/``y`` are degE7, ``z`` metres."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: int
    y: int
    z: float
    frame: int
    is_int: bool
    src: tuple[int, int]
    channel: Channel

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message, ch: Channel) -> Command:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "COMMAND_INT":
            return cls(
                msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                msg.x, msg.y, msg.z, msg.frame, True, src, ch,
            )  # fmt: skip
        frame = M.MAV_FRAME_GLOBAL if msg.command == M.MAV_CMD_DO_SET_HOME else 3
        located = msg.command in (M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_DO_SET_HOME)
        x = _deg_e7(msg.param5) if located else 0
        y = _deg_e7(msg.param6) if located else 0
        return cls(
            msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
            x, y, msg.param7, frame, False, src, ch,
        )  # fmt: skip


def _deg_e7(value: float) -> int:
    return round(value * 1e7) if math.isfinite(value) else 0


def _valid_latlon(x: int, y: int) -> bool:
    return -900_000_000 <= x <= 900_000_000 and -1_800_000_000 <= y <= 1_800_000_000


def _amsl(v: Vehicle, cmd: Command) -> float | None:
    """Altitude of a located command as AMSL metres; None if the frame is not global."""
    if cmd.frame in RELATIVE_FRAMES:
        return v.flight.home_alt() + cmd.z
    if cmd.frame in ABSOLUTE_FRAMES:
        return cmd.z
    return None


# ------------------------------------------------------------------------------ handlers
def _arm_disarm(v: Vehicle, cmd: Command) -> int:
    force = round(cmd.p2) == FORCE_MAGIC
    if cmd.p1 == 1.0:
        return v.flight.arm(force=force)
    if cmd.p1 == 0.0:
        return v.flight.disarm(force=force)
    return DENIED


def _takeoff(v: Vehicle, cmd: Command) -> int:
    alt = cmd.z
    if cmd.is_int and cmd.frame in ABSOLUTE_FRAMES:
        alt = cmd.z - v.flight.home_alt()
    return v.flight.takeoff(alt)


def _land(v: Vehicle, cmd: Command) -> int:
    return ACCEPTED if v.flight.set_mode(Mode.LAND) else FAILED


def _rtl(v: Vehicle, cmd: Command) -> int:
    return ACCEPTED if v.flight.set_mode(Mode.RTL) else FAILED


def _do_set_mode(v: Vehicle, cmd: Command) -> int:
    if not int(cmd.p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return DENIED
    return ACCEPTED if v.flight.set_mode(int(cmd.p2)) else FAILED


def _reposition(v: Vehicle, cmd: Command) -> int:
    fl = v.flight
    change_mode = int(cmd.p2) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    if fl.mode != Mode.GUIDED and not change_mode:
        return DENIED
    if not _valid_latlon(cmd.x, cmd.y) or (cmd.x == 0 and cmd.y == 0):
        return DENIED
    amsl = _amsl(v, cmd)
    if amsl is None or not math.isfinite(cmd.z):
        return DENIED  # ArduPilot: location_from_command_t rejects a NaN altitude
    if fl.mode != Mode.GUIDED and not fl.set_mode(Mode.GUIDED):
        return FAILED
    if fl.airborne and fl.armed:
        fl.guided_goto(cmd.x * 1e-7, cmd.y * 1e-7, amsl)
        if cmd.p1 > 0:
            v.fleet.kin.speed_cmd[v.i] = cmd.p1
    return ACCEPTED


def _mission_start(v: Vehicle, cmd: Command) -> int:
    """ArduCopter switches to AUTO (accepted disarmed too: the mission waits for arming)."""
    first = int(cmd.p1)
    if first > 0:
        v.runner.current = first
    if v.flight.mode == Mode.AUTO:
        if not v.runner.running and v.flight.armed:
            v.runner.start()
        return ACCEPTED
    return ACCEPTED if v.flight.set_mode(Mode.AUTO) else FAILED


def _set_message_interval(v: Vehicle, cmd: Command) -> int:
    msgid, micros = int(cmd.p1), cmd.p2
    if micros == 0:
        seconds: float | None = None
    elif micros < 0:
        seconds = math.inf
    else:
        seconds = micros / 1e6
    if not v.streams.set_interval(cmd.channel.stream_row, msgid, seconds, v.now):
        v.statustext(M.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msgid})")
        return DENIED
    return ACCEPTED


def _get_message_interval(v: Vehicle, cmd: Command) -> int:
    s = v.streams.interval_of(cmd.channel.stream_row, int(cmd.p1))
    if s is None:
        return FAILED
    interval = -1 if not math.isfinite(s) else int(s * 1e6)
    v.send(M.MAVLink_message_interval_message(int(cmd.p1), interval), cmd.channel)
    return ACCEPTED


def _request_message(v: Vehicle, cmd: Command) -> int:
    msgid = int(cmd.p1)
    if msgid in BUILDERS:
        v.send_built(msgid, cmd.channel)
        return ACCEPTED
    if msgid == M.MAVLINK_MSG_ID_PARAM_VALUE:
        return ACCEPTED  # ArduCopter accepts it and sends nothing (use PARAM_REQUEST_READ)
    return FAILED


def _request_capabilities(v: Vehicle, cmd: Command) -> int:
    v.send_built(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, cmd.channel)
    return ACCEPTED


def _get_home(v: Vehicle, cmd: Command) -> int:
    if v.flight.home is None:
        return FAILED
    v.send_built(M.MAVLINK_MSG_ID_HOME_POSITION, cmd.channel)
    return ACCEPTED


def _set_home(v: Vehicle, cmd: Command) -> int:
    fl = v.flight
    if cmd.p1 == 1.0:
        if not fl.ekf_origin:
            return FAILED
        fl.home = fl.estimated_position()
    else:
        if not _valid_latlon(cmd.x, cmd.y) or (cmd.x == 0 and cmd.y == 0):
            return DENIED
        amsl = _amsl(v, cmd)
        if amsl is None or not math.isfinite(amsl):
            return DENIED
        fl.home = (cmd.x * 1e-7, cmd.y * 1e-7, amsl)
    v.send_home()
    return ACCEPTED


def _change_speed(v: Vehicle, cmd: Command) -> int:
    if not (math.isfinite(cmd.p2) and cmd.p2 > 0):
        return DENIED
    v.fleet.kin.speed_cmd[v.i] = cmd.p2
    return ACCEPTED


def _set_mission_current(v: Vehicle, cmd: Command) -> int:
    return ACCEPTED if v.runner.set_current(int(cmd.p1)) else DENIED


def _reboot(v: Vehicle, cmd: Command) -> int:
    if int(cmd.p1) != 1:
        return UNSUPPORTED if int(cmd.p1) != 0 else ACCEPTED
    if v.flight.armed:
        return FAILED
    v.schedule_reboot()
    return ACCEPTED


def _set_servo(v: Vehicle, cmd: Command) -> int:
    """Accepted (there are no servos to move), as ArduCopter accepts it."""
    return ACCEPTED


def _terminate(v: Vehicle, cmd: Command) -> int:
    if cmd.p1 > 0.5:
        v.flight.disarm(force=True, reason="flight termination")
    return ACCEPTED


HANDLERS: dict[int, Callable[[Vehicle, Command], int]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: _takeoff,
    M.MAV_CMD_NAV_LAND: _land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl,
    M.MAV_CMD_DO_SET_MODE: _do_set_mode,
    M.MAV_CMD_DO_REPOSITION: _reposition,
    M.MAV_CMD_MISSION_START: _mission_start,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: _get_home,
    M.MAV_CMD_DO_SET_HOME: _set_home,
    M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: _reboot,
    M.MAV_CMD_DO_FLIGHTTERMINATION: _terminate,
    M.MAV_CMD_DO_SET_SERVO: _set_servo,
}


def execute(v: Vehicle, cmd: Command) -> int:
    """Run ``cmd`` on vehicle ``v``; the MAV_RESULT to acknowledge with."""
    handler = HANDLERS.get(cmd.command)
    if handler is None:
        return int(UNSUPPORTED)
    return int(handler(v, cmd))
