"""Telemetry: how each message a vehicle sends is built (which ones stream, and how often,
is :mod:`sitl._streams`).

Field values follow ArduCopter 4.5.5 SITL as a client sees them: SYS_STATUS's sensor bits,
the EKF's start-up in EKF_STATUS_REPORT flags and the pre-arm bit, HEARTBEAT STANDBY on the
ground (armed or not), GPS_RAW_INT's fix type 6 with 10 satellites, POSITION_TARGET_GLOBAL_INT
only for a position target (frame GLOBAL, AMSL), HOME_POSITION without attitude (NaN).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._geo import latlon_from_ne
from sitl._streams import STREAM_IDS

if TYPE_CHECKING:
    from sitl._vehicle import Vehicle

M = mavlink
Builder = Callable[["Vehicle"], "mavlink.MAVLink_message | None"]

# ------------------------------------------------------------------------------ builders
S = M
#: MAV_SYS_STATUS_* bits, as ArduCopter 4.5.5 SITL sets them
PRESENT = (
    S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    | S.MAV_SYS_STATUS_GEOFENCE | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_TERRAIN
    | S.MAV_SYS_STATUS_LOGGING | S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK
    | S.MAV_SYS_STATUS_SENSOR_PROPULSION
)  # fmt: skip
HEALTHY = PRESENT | S.MAV_SYS_STATUS_SENSOR_PROXIMITY  # ArduPilot: absent sensors are healthy
EKF_STARTING = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_VERT_ABS
    | M.EKF_CONST_POS_MODE
)  # 167: no absolute horizontal position yet
EKF_USING_GPS = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_HORIZ_REL
    | M.EKF_POS_HORIZ_ABS
    | M.EKF_POS_VERT_ABS
    | M.EKF_PRED_POS_HORIZ_REL
    | M.EKF_PRED_POS_HORIZ_ABS
)  # 831
TARGET_MASK = 0xFDF8  # POSITION_TARGET_GLOBAL_INT: position only (ArduCopter's TYPE_MASK)
GPS_FIX = M.GPS_FIX_TYPE_RTK_FIXED  # what ArduCopter SITL's simulated u-blox reports
GPS_SATELLITES = 10
_POSITION_MODES = {3, 4, 5, 6, 16, 17}
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (5 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)  # ArduCopter's, less FTP, attitude/local targets, terrain, compass calibration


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
    else:  # ArduCopter: STANDBY while landed (armed or not), ACTIVE in flight
        status = M.MAV_STATE_ACTIVE if fl.airborne else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(fl.mode), status, 3
    )


def sys_status(v: Vehicle) -> mavlink.MAVLink_message:
    """Sensor bits as ArduCopter SITL's: GPS once it has a fix, the AHRS enabled and healthy
    once the EKF has its origin, the pre-arm bit healthy once the EKF uses GPS."""
    f, i = v.fleet, v.i
    b = f.batt
    present, healthy = PRESENT, HEALTHY
    if not f.has_fix[i]:
        present &= ~S.MAV_SYS_STATUS_SENSOR_GPS
        healthy &= ~S.MAV_SYS_STATUS_SENSOR_GPS
    enabled = present
    if v.params["FENCE_ENABLE"] == 0:
        enabled &= ~S.MAV_SYS_STATUS_GEOFENCE
    if not f.ekf_origin[i]:
        enabled &= ~S.MAV_SYS_STATUS_AHRS
        healthy &= ~S.MAV_SYS_STATUS_AHRS
    if not f.ekf_ready[i]:
        healthy &= ~S.MAV_SYS_STATUS_PREARM_CHECK
    if b.empty(i):
        healthy &= ~(S.MAV_SYS_STATUS_SENSOR_BATTERY | S.MAV_SYS_STATUS_PREARM_CHECK)
    volts = b.voltage_of(i)
    return M.MAVLink_sys_status_message(
        present, enabled, healthy, 150, min(int(volts * 1000), 65535), _i16(b.current_a[i] * 100),
        battery_remaining(v), 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def ekf_status_report(v: Vehicle) -> mavlink.MAVLink_message:
    """NavEKF3's flags: 167 (constant position mode) until it uses GPS, then 831."""
    if v.fleet.ekf_ready[v.i]:
        return M.MAVLink_ekf_status_report_message(EKF_USING_GPS, 0.003, 0.0004, 0.00006, 0.008, 0)
    return M.MAVLink_ekf_status_report_message(EKF_STARTING, 0.0, 0.00002, 0.006, 0.00001, 0)


def battery_remaining(v: Vehicle) -> int:
    """Per cent left as ArduPilot's monitor says it: the charge drawn against the pack's
    ``BATT_CAPACITY`` (mAh), rounded down; -1 (unknown) without a capacity; 0 once failed.
    Not the energy left: while the voltage is above nominal, charge runs out slower."""
    b, i = v.fleet.batt, v.i
    if b.failed[i]:
        return 0
    capacity = float(v.params["BATT_CAPACITY"])
    if capacity <= 0.0:
        return -1
    left = 100.0 * (1.0 - float(b.consumed_mah[i]) / capacity)
    return min(max(math.floor(left + 1e-9), 0), 100)


def gps_raw_int(v: Vehicle) -> mavlink.MAVLink_message:
    f, i = v.fleet, v.i
    usec = int((v.now - float(f.boot_time[i])) * 1e6)
    if not f.has_fix[i]:
        return M.MAVLink_gps_raw_int_message(
            usec, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 9999, 9999, 0, 0, 0, 0, 0, 0, 0, 0, 0
        )
    lat, lon, alt = reported_position(v)
    vel = f.kin.vel[i]
    speed = math.hypot(vel[0], vel[1])
    cog = (math.degrees(math.atan2(vel[1], vel[0])) % 360.0) if speed > 0.2 else 0.0
    h_acc = int(max(300.0, 1000.0 * 2.0 * float(f.kin.gps_sigma[i])))
    return M.MAVLink_gps_raw_int_message(
        usec, GPS_FIX, round(lat * 1e7), round(lon * 1e7), int(alt * 1000), 121, 200,
        min(int(speed * 100), 65535), int(cog * 100) % 36000, GPS_SATELLITES,
        int(alt * 1000), h_acc, h_acc, 40, 0, 0,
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
    total = max(len(r.items) - 1, 0)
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
    elif 0 <= remaining < 10:
        state, fault = M.MAV_BATTERY_CHARGE_STATE_CRITICAL, 0
    elif 0 <= remaining < 20:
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
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_MC, landed)


def home_position(v: Vehicle) -> mavlink.MAVLink_message | None:
    home = v.flight.home
    if home is None:
        return None
    n, e, u = v.flight.local_of(*home)
    nan = math.nan
    return M.MAVLink_home_position_message(
        round(home[0] * 1e7), round(home[1] * 1e7), int(home[2] * 1000),
        n, e, -u, [nan, nan, nan, nan], 0.0, 0.0, 0.0,
        int((v.now - float(v.fleet.boot_time[v.i])) * 1e6),
    )  # fmt: skip


def gps_global_origin(v: Vehicle) -> mavlink.MAVLink_message | None:
    origin = v.flight.origin
    if origin is None:
        return None
    return M.MAVLink_gps_global_origin_message(
        round(origin[0] * 1e7), round(origin[1] * 1e7), int(origin[2] * 1000),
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


def position_target_global_int(v: Vehicle) -> mavlink.MAVLink_message | None:
    """Only while flying to a position (ArduCopter's ``get_wp``: a GUIDED position target, an
    AUTO waypoint): frame GLOBAL, altitude AMSL. Velocity targets, takeoff and landing have
    none, so the message is not sent."""
    if not v.flight.reports_target:
        return None
    f, i = v.fleet, v.i
    t = f.kin.target[i]
    lat, lon = latlon_from_ne(float(f.lat0[i]), float(f.lon0[i]), float(t[0]), float(t[1]))
    return M.MAVLink_position_target_global_int_message(
        time_boot_ms(v), M.MAV_FRAME_GLOBAL, TARGET_MASK, round(float(lat) * 1e7),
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


def timesync(v: Vehicle) -> mavlink.MAVLink_message:
    """ArduPilot's own time-sync request (every 10 s): tc1 0, ts1 its time since boot in ns."""
    return M.MAVLink_timesync_message(0, int((v.now - float(v.fleet.boot_time[v.i])) * 1e9))


def system_time(v: Vehicle) -> mavlink.MAVLink_message:
    return M.MAVLink_system_time_message(int(time.time() * 1e6), time_boot_ms(v))


def autopilot_version(v: Vehicle) -> mavlink.MAVLink_message:
    return M.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, list(b"sitlstub"), [0] * 8, [0] * 8,
        0, 0, v.sysid, [0] * 18,
    )  # fmt: skip


BUILDERS: dict[int, Builder] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_TIMESYNC: timesync,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_WIND: wind,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status_report,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}
STREAM_BUILDERS: list[Builder] = [BUILDERS[msgid] for msgid in STREAM_IDS]
