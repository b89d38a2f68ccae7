"""Telemetry: which messages each vehicle streams at what rate, and how each is built.

Rates are in simulated time. Defaults follow ArduCopter's usual stream rates; a client changes
them with MAV_CMD_SET_MESSAGE_INTERVAL (or the legacy REQUEST_DATA_STREAM) and asks for a
single message with MAV_CMD_REQUEST_MESSAGE. Intervals are per vehicle (all its links).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._geo import latlon_from_ne
from sitl._physics import FloatArr

if TYPE_CHECKING:
    from sitl._vehicle import Vehicle

M = mavlink
Builder = Callable[["Vehicle"], "mavlink.MAVLink_message | None"]

# (message id, default rate Hz in simulated time; 0 = only on request)
STREAM_RATES: list[tuple[int, float]] = [
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 2.0),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0),
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 4.0),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 2.0),
    (M.MAVLINK_MSG_ID_BATTERY_STATUS, 2.0),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 0.5),
    (M.MAVLINK_MSG_ID_ATTITUDE, 0.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 0.0),
    (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0.0),
    (M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 0.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 0.0),
    (M.MAVLINK_MSG_ID_WIND, 0.0),
]
STREAM_INDEX = {msgid: k for k, (msgid, _) in enumerate(STREAM_RATES)}
DATA_STREAMS: dict[int, list[int]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: [1, 2, 4, 11],
    M.MAV_DATA_STREAM_POSITION: [3, 10],
    M.MAV_DATA_STREAM_EXTRA1: [8],
    M.MAV_DATA_STREAM_EXTRA2: [9],
    M.MAV_DATA_STREAM_EXTRA3: [5, 6, 12, STREAM_INDEX[M.MAVLINK_MSG_ID_WIND]],
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = sorted({k for v in DATA_STREAMS.values() for k in v})


class Streams:
    """Per-vehicle, per-message intervals and due times (arrays ``(n, messages)``)."""

    def __init__(self, n: int, seed: int = 0) -> None:
        rates = np.array([hz for _, hz in STREAM_RATES])
        self.default: FloatArr = np.where(rates > 0, 1.0 / np.maximum(rates, 1e-12), np.inf)
        self.interval: FloatArr = np.tile(self.default, (n, 1))
        self._rng = np.random.default_rng(seed)
        self.next_due: FloatArr = np.full((n, len(STREAM_RATES)), np.inf)
        for i in range(n):
            self.reset(i, 0.0)

    def reset(self, i: int, t: float) -> None:
        """Back to default rates (boot), with a random phase so vehicles do not burst together."""
        self.interval[i] = self.default
        self._rephase(i, t)

    def _rephase(self, i: int, t: float) -> None:
        iv = self.interval[i]
        phase = self._rng.random(len(iv)) * np.where(np.isfinite(iv), iv, 0.0)
        self.next_due[i] = np.where(np.isfinite(iv), t + phase, np.inf)

    def set_interval(self, i: int, msgid: int, seconds: float | None, t: float) -> bool:
        """``seconds`` None = default, inf = off. False if the message cannot be streamed."""
        k = STREAM_INDEX.get(msgid)
        if k is None:
            return False
        value = self.default[k] if seconds is None else seconds
        self.interval[i, k] = value
        self.next_due[i, k] = t if math.isfinite(value) else np.inf
        return True

    def set_data_stream(self, i: int, stream_id: int, hz: float, t: float) -> None:
        for k in DATA_STREAMS.get(stream_id, []):
            self.interval[i, k] = 1.0 / hz if hz > 0 else np.inf
            self.next_due[i, k] = t if hz > 0 else np.inf

    def due(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Vehicle and message indices due at ``t``; their next due time is advanced."""
        mask = self.next_due <= t
        if not mask.any():
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        vi, si = np.nonzero(mask)
        nd = self.next_due[vi, si] + self.interval[vi, si]
        self.next_due[vi, si] = np.where(nd <= t, t + self.interval[vi, si], nd)
        return vi, si


# ------------------------------------------------------------------------------ builders
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
)  # fmt: skip
_POSITION_MODES = {3, 4, 5, 6, 16, 17}
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
)  # fmt: skip


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(x)))


def _i32(x: float) -> int:
    return max(-(2**31), min(2**31 - 1, int(x)))


def time_boot_ms(v: Vehicle) -> int:
    return max(0, int((v.now - float(v.fleet.boot_time[v.i])) * 1000.0)) & 0xFFFFFFFF


def reported_position(v: Vehicle) -> tuple[float, float, float]:
    """GPS-noisy latitude, longitude, AMSL altitude."""
    f, i = v.fleet, v.i
    p = f.kin.pos[i] + f.kin.gps_err[i]
    lat, lon = latlon_from_ne(float(f.lat0[i]), float(f.lon0[i]), float(p[0]), float(p[1]))
    return float(lat), float(lon), float(f.alt0[i] + p[2])


def heartbeat(v: Vehicle) -> mavlink.MAVLink_message:
    fl = v.flight
    base = (
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    )
    if int(fl.mode) in _POSITION_MODES:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if fl.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if v.fleet.batt.empty(v.i):
        status = M.MAV_STATE_CRITICAL
    else:
        status = M.MAV_STATE_ACTIVE if fl.armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(fl.mode), status, 3
    )


def sys_status(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    b = f.batt
    healthy = _SENSORS
    if not f.has_fix[i]:
        healthy &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
    if b.empty(i):
        healthy &= ~(M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)
    volts = b.voltage_of(i)
    return M.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, healthy, 150, min(int(volts * 1000), 65535), _i16(b.current_a[i] * 100),
        battery_remaining(v), 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def battery_remaining(v: Vehicle) -> int:
    return math.floor(v.fleet.batt.soc_of(v.i) * 100.0 + 1e-9)


def gps_raw_int(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    usec = int((v.now - float(f.boot_time[i])) * 1e6)
    if not f.has_fix[i]:
        return M.MAVLink_gps_raw_int_message(
            usec, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 9999, 9999, 0, 0, 3, 0, 0, 0, 0, 0, 0
        )
    lat, lon, alt = reported_position(v)
    vel = f.kin.vel[i]
    speed = math.hypot(vel[0], vel[1])
    cog = (math.degrees(math.atan2(vel[1], vel[0])) % 360.0) if speed > 0.2 else 0.0
    h_acc = int(max(300.0, 1000.0 * 2.0 * float(f.kin.gps_sigma[i])))
    return M.MAVLink_gps_raw_int_message(
        usec, M.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
        int(alt * 1000), 80, 120, min(int(speed * 100), 65535), int(cog * 100) % 36000, 14,
        int(alt * 1000), h_acc, int(h_acc * 1.5), 150, 0, 0,
    )  # fmt: skip


def global_position_int(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    if not f.has_fix[i]:
        return M.MAVLink_global_position_int_message(time_boot_ms(v), 0, 0, 0, 0, 0, 0, 0, 0)
    lat, lon, alt = reported_position(v)
    vel = f.kin.vel[i]
    hdg = int(math.degrees(float(f.kin.yaw[i])) % 360.0 * 100) % 36000
    return M.MAVLink_global_position_int_message(
        time_boot_ms(v), round(lat * 1e7), round(lon * 1e7), int(alt * 1000),
        int((alt - v.flight.home_alt()) * 1000), _i16(vel[0] * 100), _i16(vel[1] * 100),
        _i16(-vel[2] * 100), hdg,
    )  # fmt: skip


def mission_current(v: Vehicle) -> mavlink.MAVLink_message:
    r = v.runner
    count = len(r.items)
    total = count - 1 if count > 1 else 0xFFFF
    return M.MAVLink_mission_current_message(
        r.current, total, r.state(), 1 if int(v.flight.mode) == 3 else 0
    )


def battery_status(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    b = f.batt
    volts = b.voltage_of(i)
    cells = [min(int(volts * 1000), 65534)] + [0xFFFF] * 9
    remaining = battery_remaining(v)
    consumed_wh = float(b.capacity_wh[i] - b.energy_wh[i])
    power = float(b.power_w[i])
    t_left = int(float(b.energy_wh[i]) * 3600.0 / power) if power > 1.0 else 0
    if b.failed[i]:
        state, fault = M.MAV_BATTERY_CHARGE_STATE_FAILED, M.MAV_BATTERY_FAULT_CELL_FAIL
    elif b.energy_wh[i] <= 0:
        state, fault = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY, M.MAV_BATTERY_FAULT_DEEP_DISCHARGE
    elif remaining < 10:
        state, fault = M.MAV_BATTERY_CHARGE_STATE_CRITICAL, 0
    elif remaining < 20:
        state, fault = M.MAV_BATTERY_CHARGE_STATE_LOW, 0
    else:
        state, fault = M.MAV_BATTERY_CHARGE_STATE_OK, 0
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells,
        _i16(b.current_a[i] * 100), _i32(b.consumed_mah[i]), _i32(consumed_wh * 36.0),
        remaining, _i32(t_left), state, [0, 0, 0, 0], 0, fault,
    )  # fmt: skip


def extended_sys_state(v: Vehicle) -> mavlink.MAVLink_message:
    k, i = v.fleet.kin, v.i
    if not k.airborne[i]:
        landed = M.MAV_LANDED_STATE_ON_GROUND
    elif k.landing[i]:
        landed = M.MAV_LANDED_STATE_LANDING
    elif v.flight.taking_off:
        landed = M.MAV_LANDED_STATE_TAKEOFF
    else:
        landed = M.MAV_LANDED_STATE_IN_AIR
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)


def home_position(v: Vehicle) -> mavlink.MAVLink_message | None:
    home = v.flight.home
    if home is None:
        return None
    n, e, u = v.flight.local_of(*home)
    return M.MAVLink_home_position_message(
        round(home[0] * 1e7), round(home[1] * 1e7), int(home[2] * 1000),
        n, e, -u, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        int((v.now - float(v.fleet.boot_time[v.i])) * 1e6),
    )  # fmt: skip


def attitude(v: Vehicle) -> mavlink.MAVLink_message:
    k = v.fleet.kin
    roll, pitch = k.lean_angles(v.i)
    yaw = float(k.yaw[v.i])
    return M.MAVLink_attitude_message(time_boot_ms(v), roll, pitch, yaw, 0.0, 0.0, 0.0)


def vfr_hud(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    vel = f.kin.vel[i]
    ground = math.hypot(vel[0], vel[1])
    va = f.kin.air_velocity(i)
    air = math.hypot(va[0], va[1])
    hdg = int(math.degrees(float(f.kin.yaw[i])) % 360.0)
    throttle = int(min(100.0, 100.0 * float(f.batt.power_w[i]) / (2 * float(f.batt.p_hover[i]))))
    _, _, alt = reported_position(v)
    return M.MAVLink_vfr_hud_message(air, ground, hdg, throttle, alt, float(vel[2]))


def local_position_ned(v: Vehicle) -> mavlink.MAVLink_message:
    k, i = v.fleet.kin, v.i
    p, vel = k.estimate(i), k.vel[i]
    return M.MAVLink_local_position_ned_message(
        time_boot_ms(v), float(p[0]), float(p[1]), float(-p[2]),
        float(vel[0]), float(vel[1]), float(-vel[2]),
    )  # fmt: skip


def position_target_global_int(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    t = f.kin.target[i]
    lat, lon = latlon_from_ne(float(f.lat0[i]), float(f.lon0[i]), float(t[0]), float(t[1]))
    return M.MAVLink_position_target_global_int_message(
        time_boot_ms(v), M.MAV_FRAME_GLOBAL_INT, 0x0DF8, round(float(lat) * 1e7),
        round(float(lon) * 1e7), float(f.alt0[i] + t[2]), 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def wind(v: Vehicle) -> mavlink.MAVLink_message:
    """The autopilot's wind estimate (ArduPilot WIND: the direction it blows *from*, as
    ``degrees(atan2(-east, -north))``, so -180..180; speed; vertical speed, 0 from the EKF).

    As on ArduCopter 4.5.5, the estimate stays zero (0 m/s "from" -180°) unless EKF3 drag
    fusion is configured (EK3_DRAG_BCOEF_X/_Y or EK3_DRAG_MCOEF) and the vehicle has flown.
    """
    wn, we = (float(x) for x in v.fleet.kin.wind_est[v.i])
    return M.MAVLink_wind_message(math.degrees(math.atan2(-we, -wn)), math.hypot(wn, we), 0.0)


def system_time(v: Vehicle) -> mavlink.MAVLink_message:
    return M.MAVLink_system_time_message(int(time.time() * 1e6), time_boot_ms(v))


def autopilot_version(v: Vehicle) -> mavlink.MAVLink_message:
    return M.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, list(b"sitlstub"), [0] * 8, [0] * 8,
        0, 0, v.sysid, [0] * 18,
    )  # fmt: skip


BUILDERS: dict[int, Builder] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_WIND: wind,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
STREAM_BUILDERS: list[Builder] = [BUILDERS[msgid] for msgid, _ in STREAM_RATES]
