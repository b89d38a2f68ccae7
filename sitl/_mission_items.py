"""Mission items as ArduCopter 4.5.5 stores them (AP_Mission): what an upload accepts, and
what reads back.

ArduPilot does not keep the MISSION_ITEM_INT it receives: it converts it to its own compact
command and converts that back on download. So a waypoint uploaded in frame 6
(GLOBAL_RELATIVE_ALT_INT) reads back in frame 3 (GLOBAL_RELATIVE_ALT), frame 5 in 0, 11 in 10;
commands without a location read back in frame 0; ``current`` reads back 0 and
``autocontinue`` 1; and only the parameters a command stores survive (NAV_WAYPOINT keeps its
hold time, in whole seconds, and loses its acceptance radius, pass radius and yaw). The
conversions here are ArduPilot's for the commands this stand-in flies and a few others; other
accepted commands keep their four parameters.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

M = mavlink
MISSION = M.MAV_MISSION_TYPE_MISSION
FENCE = M.MAV_MISSION_TYPE_FENCE
RALLY = M.MAV_MISSION_TYPE_RALLY

GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}  # GLOBAL, RELATIVE_ALT, *_INT, TERRAIN_ALT(_INT)
ABSOLUTE_IN = {M.MAV_FRAME_MISSION, M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}
RELATIVE_IN = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
TERRAIN_IN = {M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
LOCATION_ALT_MAX_M = 83_000.0
FENCE_COMMANDS = {5000, 5001, 5002, 5003, 5004}
RALLY_COMMANDS = {5100}
MISSION_COMMANDS = {
    16, 17, 18, 19, 20, 21, 22, 30, 31, 82, 83, 92, 93, 94, 112, 113, 114, 115, 159,
    177, 178, 179, 181, 183, 184, 189, 191, 193, 194, 195, 196, 197, 200, 201, 202,
    203, 205, 206, 207, 208, 211, 212, 214, 215, 216, 217, 218, 219, 220, 222, 223,
    2000, 2001, 2500, 2501, 3000, 42600,
}  # fmt: skip
# AP_Mission::stored_in_location: these keep a latitude, longitude and altitude
LOCATED = {16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 189, 191, 201, 84, 85, 94}
NAN_PARAM4_OK = {16, 21, 22, 84}  # AP_Mission::sanity_check_params
XYZ_PARAMS = {202, 203}  # DIGICAM_CONFIGURE / _CONTROL keep x, y, z as parameters


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One stored item (MISSION_ITEM_INT fields; x/y are degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    mission_type: int = MISSION

    def message(self, target: tuple[int, int], current: bool) -> mavlink.MAVLink_message:
        return M.MAVLink_mission_item_int_message(
            target[0], target[1], self.seq, self.frame, self.command, int(current),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type,
        )  # fmt: skip

    def float_message(self, target: tuple[int, int], current: bool) -> mavlink.MAVLink_message:
        # ArduCopter 4.5.5 sends a fence point's degE7 unscaled in MISSION_ITEM's float x/y
        scale = 1e-7 if self.frame in GLOBAL_FRAMES and self.mission_type != FENCE else 1.0
        return M.MAVLink_mission_item_message(
            target[0], target[1], self.seq, self.frame, self.command, int(current),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x * scale, self.y * scale, self.z, self.mission_type,
        )  # fmt: skip


def item_from_message(msg: mavlink.MAVLink_message) -> MissionItem:
    """MISSION_ITEM_INT or MISSION_ITEM (float lat/lon) → :class:`MissionItem`."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1.0
        x, y = round(x * scale), round(y * scale)
    return MissionItem(
        seq=msg.seq, frame=msg.frame, command=msg.command, param1=msg.param1,
        param2=msg.param2, param3=msg.param3, param4=msg.param4, x=int(x), y=int(y),
        z=msg.z, autocontinue=msg.autocontinue, mission_type=msg.mission_type,
    )  # fmt: skip


def _u16(x: float) -> float:
    """A parameter ArduPilot stores in ``uint16_t p1`` (truncated, wrapped)."""
    return float(int(x) & 0xFFFF)


def _i16(x: float) -> float:
    v = int(x) & 0xFFFF
    return float(v - 0x10000 if v >= 0x8000 else v)


def _u8(x: float) -> float:
    return float(int(x) & 0xFF)


def _f32(x: float) -> float:
    return x


def _sign(x: float) -> float:
    return -1.0 if x < 0 else 1.0


Params = tuple[float, float, float, float]
# what each command keeps of param1..4 and how it reads back (mission_cmd_to_mavlink_int)
_STORED: dict[int, Callable[[Params], Params]] = {
    16: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # NAV_WAYPOINT: hold time only (Copter)
    17: lambda p: (0.0, 0.0, _u16(abs(p[2])) * _sign(p[2]), 0.0),  # LOITER_UNLIM: radius
    18: lambda p: (_u8(p[0]), 0.0, _u8(abs(p[2])) * _sign(p[2]), float(p[3] > 0)),
    19: lambda p: (_u16(p[0]), 0.0, _sign(p[2]), float(p[3] > 0)),  # LOITER_TIME
    20: lambda p: (0.0, 0.0, 0.0, 0.0),  # RETURN_TO_LAUNCH
    21: lambda p: (_u16(p[0]), 0.0, 0.0, -1.0 if p[3] < 0 else 1.0),  # LAND
    22: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # TAKEOFF: pitch (plane)
    82: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # SPLINE_WAYPOINT: hold time
    112: lambda p: (_f32(p[0]), 0.0, 0.0, 0.0),  # CONDITION_DELAY
    114: lambda p: (_f32(p[0]), 0.0, 0.0, 0.0),  # CONDITION_DISTANCE
    176: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # DO_SET_MODE
    177: lambda p: (_u16(p[0]), _i16(p[1]), 0.0, 0.0),  # DO_JUMP: target, repeat count
    178: lambda p: (_u8(p[0]), _f32(p[1]), _f32(p[2]), 0.0),  # DO_CHANGE_SPEED
    179: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # DO_SET_HOME
    183: lambda p: (_u16(p[0]), _u16(p[1]), 0.0, 0.0),  # DO_SET_SERVO
    189: lambda p: (0.0, 0.0, 0.0, 0.0),  # DO_LAND_START
    201: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # DO_SET_ROI
    207: lambda p: (_u16(p[0]), 0.0, 0.0, 0.0),  # DO_FENCE_ENABLE
}


def _check_params(item: MissionItem) -> int:
    p = (item.param1, item.param2, item.param3, item.param4)
    errors = (
        M.MAV_MISSION_INVALID_PARAM1, M.MAV_MISSION_INVALID_PARAM2,
        M.MAV_MISSION_INVALID_PARAM3, M.MAV_MISSION_INVALID_PARAM4,
    )  # fmt: skip
    for k, value in enumerate(p):
        nan_ok = k == 3 and item.command in NAN_PARAM4_OK
        if math.isinf(value) or (math.isnan(value) and not nan_ok):
            return int(errors[k])
    return int(M.MAV_MISSION_ACCEPTED)


def _check_location(item: MissionItem) -> int:
    if not -900_000_000 <= item.x <= 900_000_000:
        return int(M.MAV_MISSION_INVALID_PARAM5_X)
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return int(M.MAV_MISSION_INVALID_PARAM6_Y)
    if math.isnan(item.z) or abs(item.z) >= LOCATION_ALT_MAX_M:
        return int(M.MAV_MISSION_INVALID_PARAM7)
    if item.frame not in ABSOLUTE_IN | RELATIVE_IN | TERRAIN_IN:
        return int(M.MAV_MISSION_UNSUPPORTED_FRAME)
    return int(M.MAV_MISSION_ACCEPTED)


def _stored_mission_item(item: MissionItem) -> tuple[int, MissionItem | None]:
    if item.command == 0:
        return int(M.MAV_MISSION_INVALID), None  # reserved for 16-bit command ids
    result = _check_params(item)
    if result == M.MAV_MISSION_ACCEPTED and item.command not in MISSION_COMMANDS:
        result = int(M.MAV_MISSION_UNSUPPORTED)
    located = item.command in LOCATED
    if result == M.MAV_MISSION_ACCEPTED and located:
        result = _check_location(item)
    if result != M.MAV_MISSION_ACCEPTED:
        return result, None
    convert = _STORED.get(item.command)
    p = (item.param1, item.param2, item.param3, item.param4)
    params = convert(p) if convert is not None else p
    if located:
        if item.frame in TERRAIN_IN:
            frame = M.MAV_FRAME_GLOBAL_TERRAIN_ALT
        elif item.frame in RELATIVE_IN:
            frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
        else:
            frame = M.MAV_FRAME_GLOBAL
        x, y, z = item.x, item.y, math.trunc(item.z * 100.0) / 100.0  # int32 centimetres
    elif item.command in XYZ_PARAMS:
        frame, x, y, z = M.MAV_FRAME_GLOBAL, item.x, item.y, item.z
    else:
        frame, x, y, z = M.MAV_FRAME_GLOBAL, 0, 0, 0.0
    return int(M.MAV_MISSION_ACCEPTED), replace(
        item, frame=frame, param1=params[0], param2=params[1], param3=params[2],
        param4=params[3], x=x, y=y, z=z, autocontinue=1,
    )  # fmt: skip


def _check_fence_or_rally(item: MissionItem, allowed: set[int]) -> int:
    if item.command not in allowed:
        return int(M.MAV_MISSION_UNSUPPORTED)
    if item.frame not in GLOBAL_FRAMES | {2}:
        return int(M.MAV_MISSION_UNSUPPORTED_FRAME)
    if not -900_000_000 <= item.x <= 900_000_000:
        return int(M.MAV_MISSION_INVALID_PARAM5_X)
    if not -1_800_000_000 <= item.y <= 1_800_000_000:
        return int(M.MAV_MISSION_INVALID_PARAM6_Y)
    return int(M.MAV_MISSION_ACCEPTED)


def stored_item(item: MissionItem, mission_type: int) -> tuple[int, MissionItem | None]:
    """The MAV_MISSION_RESULT of storing ``item`` in a plan of ``mission_type``, and the item
    as it will read back (None unless accepted)."""
    if item.mission_type != mission_type:
        return int(M.MAV_MISSION_INVALID), None
    if mission_type == MISSION:
        return _stored_mission_item(item)
    allowed = FENCE_COMMANDS if mission_type == FENCE else RALLY_COMMANDS
    result = _check_fence_or_rally(item, allowed)
    if result != M.MAV_MISSION_ACCEPTED:
        return result, None
    if mission_type == FENCE:
        return result, _stored_fence_item(item)
    return result, item


def _stored_fence_item(item: MissionItem) -> MissionItem:
    """A fence point as ArduCopter 4.5.5 reads it back: frame 0, autocontinue 0, no altitude;
    a polygon vertex keeps its vertex count (uint8), a circle its radius, a return point only
    its place."""
    p1 = item.param1
    if item.command in (5001, 5002):
        p1 = _u8(p1)
    elif item.command == 5000:
        p1 = 0.0
    return replace(
        item, frame=M.MAV_FRAME_GLOBAL, autocontinue=0, z=0.0, param1=p1, param2=0.0,
        param3=0.0, param4=0.0,
    )  # fmt: skip
