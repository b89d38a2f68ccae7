"""The flight controller as the agent sees it: its telemetry, and the commands it accepts.

Only what real autopilots accept is used: COMMAND_LONG (DO_SET_MODE, COMPONENT_ARM_DISARM,
NAV_TAKEOFF, NAV_LAND, SET_MESSAGE_INTERVAL), PARAM_REQUEST_READ of the battery capacity and
the speed limits, and SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT with a
position + velocity + acceleration type mask: the moving reference on the planned leg
(:mod:`firmware_rules._track`), streamed at ``SETPOINT_HZ`` of the autopilot's own clock.
Firmware differences live in a :class:`Profile`:

- ArduPilot (ArduCopter): GUIDED (custom mode 4) before arming, NAV_TAKEOFF param7 relative
  to home, GUIDED "posvelaccel" targets (the target advances with its velocity and
  acceleration between messages; GUID_TIMEOUT, 3 s by default, stops it if the stream stops),
  LAND mode 9, capacity from BATT_CAPACITY, limits from WPNAV_SPEED, WPNAV_SPEED_UP,
  WPNAV_SPEED_DN, WPNAV_ACCEL (cm) and WPNAV_JERK (m/s³).
- PX4 (written to the PX4 offboard rules, not yet flown here): arm, NAV_TAKEOFF with param7
  AMSL, then OFFBOARD with the same setpoints, AUTO_LAND, BAT1_CAPACITY, MPC_XY_CRUISE,
  MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN, MPC_ACC_HOR, MPC_JERK_AUTO (m).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._energy import BatteryReading
from firmware_rules._geo import Position
from firmware_rules._track import Limits, Setpoint

M = mavlink
AUTOPILOT_COMPID = 1
POSITION_VELOCITY_ACCEL = 0x0C00  # ignore yaw and yaw rate
SETPOINT_HZ = 5.0  #: reference updates per second of autopilot time
FIX_3D = M.GPS_FIX_TYPE_3D_FIX
HEARTBEAT_TIMEOUT_S = 3.0
STREAM_CHECK_S = 5.0
STREAM_STALE_S = 3.0

#: messages the agent needs and the interval it asks for (microseconds)
STREAMS: dict[int, int] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 100_000,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 500_000,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 500_000,
    M.MAVLINK_MSG_ID_SYS_STATUS: 500_000,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 500_000,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2_000_000,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1_000_000,
}
#: EKF_STATUS_REPORT: the estimator has an absolute horizontal position (arming needs it) ...
EKF_POSITION = M.EKF_POS_HORIZ_ABS
#: ... and is not in constant-position mode (no GPS fused yet: "Arm: Need Position Estimate")
EKF_NO_POSITION = M.EKF_CONST_POS_MODE


@dataclass(frozen=True, slots=True)
class Profile:
    """How one autopilot firmware is flown."""

    name: str
    guided_mode: int
    land_mode: int
    guided_before_arm: bool
    takeoff_amsl: bool
    capacity_param: str
    #: parameters holding the horizontal, climb and descent speeds and the acceleration
    limit_params: tuple[str, str, str, str]
    limit_scale: float  #: parameter units per metre (ArduPilot: cm)
    jerk_param: str  #: the path's jerk limit, m/s³
    ekf_report: bool = True  #: sends EKF_STATUS_REPORT (ArduPilot); arming waits for it

    def mode_params(self, mode: int) -> tuple[float, float, float]:
        """DO_SET_MODE param1..3 for a custom mode."""
        flag = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.name == "PX4":
            return flag, float((mode >> 16) & 0xFF), float((mode >> 24) & 0xFF)
        return flag, float(mode), 0.0


ARDUPILOT = Profile(
    "ArduPilot", 4, 9, True, False, "BATT_CAPACITY",
    ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "WPNAV_ACCEL"), 100.0, "WPNAV_JERK",
)  # fmt: skip
PX4 = Profile(
    "PX4", 6 << 16, (4 << 16) | (6 << 24), False, True, "BAT1_CAPACITY",
    ("MPC_XY_CRUISE", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_ACC_HOR"), 1.0,
    "MPC_JERK_AUTO", ekf_report=False,
)  # fmt: skip


def profile_for(autopilot: int) -> Profile:
    return PX4 if autopilot == M.MAV_AUTOPILOT_PX4 else ARDUPILOT


@dataclass(slots=True)
class Telemetry:
    """Latest values reported by the autopilot (``None``: not reported yet)."""

    heartbeat_at: float | None = None
    autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    custom_mode: int = -1
    armed: bool = False
    fix_type: int = 0
    position: Position | None = None  #: altitude relative to the autopilot's home
    position_clock: float | None = None  #: its time_boot_ms, in seconds (the autopilot's clock)
    landed_state: int | None = None
    ekf_flags: int | None = None  #: EKF_STATUS_REPORT flags
    home_amsl: float | None = None
    alt_amsl: float | None = None
    battery: BatteryReading = field(default_factory=BatteryReading)
    battery_at: float | None = None
    capacity_mah: float | None = None
    limits: dict[str, float] = field(default_factory=dict)  #: limit parameter -> value read
    seen: dict[int, float] = field(default_factory=dict)  #: msgid -> last arrival


Send = Callable[[mavlink.MAVLink_message], None]


class Autopilot:
    """Telemetry of system ``sysid``'s autopilot (compid 1) and the commands sent to it."""

    def __init__(self, send: Send, sysid: int, *, boot: float) -> None:
        self._send = send
        self.sysid = sysid
        self.t = Telemetry()
        self.profile = ARDUPILOT
        self._boot = boot
        self._acks: dict[int, int] = {}
        self._sent: dict[int, tuple[float, int]] = {}  # command -> (sent at, attempts)
        self._streams_at = -math.inf
        self._param_asks = 0

    # ---------------------------------------------------------------------- telemetry
    def handle(self, msg: mavlink.MAVLink_message, now: float) -> None:
        """Take in a message from the autopilot (caller checked sysid and compid 1)."""
        t = self.t
        t.seen[msg.get_msgId()] = now
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            t.heartbeat_at = now
            t.autopilot = int(msg.autopilot)
            self.profile = profile_for(t.autopilot)
            t.custom_mode = int(msg.custom_mode)
            t.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "GLOBAL_POSITION_INT":
            if msg.lat != 0 or msg.lon != 0:
                t.position = Position(msg.lat * 1e-7, msg.lon * 1e-7, msg.relative_alt / 1000.0)
                t.position_clock = msg.time_boot_ms / 1000.0
                t.alt_amsl = msg.alt / 1000.0
        elif kind == "GPS_RAW_INT":
            t.fix_type = int(msg.fix_type)
        elif kind == "EXTENDED_SYS_STATE":
            t.landed_state = int(msg.landed_state)
        elif kind == "EKF_STATUS_REPORT":
            t.ekf_flags = int(msg.flags)
        elif kind == "HOME_POSITION":
            t.home_amsl = msg.altitude / 1000.0
        elif kind == "BATTERY_STATUS":
            if int(msg.id) == 0:
                t.battery = BatteryReading(
                    remaining_pct=None
                    if msg.battery_remaining < 0
                    else float(msg.battery_remaining),
                    consumed_mah=None if msg.current_consumed < 0 else float(msg.current_consumed),
                    consumed_hj=None if msg.energy_consumed < 0 else float(msg.energy_consumed),
                )
                t.battery_at = now
        elif kind == "SYS_STATUS":
            battery_status = t.seen.get(M.MAVLINK_MSG_ID_BATTERY_STATUS)
            if msg.battery_remaining >= 0 and (
                battery_status is None or now - battery_status > 3.0
            ):
                t.battery = BatteryReading(remaining_pct=float(msg.battery_remaining))
                t.battery_at = now
        elif kind == "PARAM_VALUE":
            name = msg.param_id.split("\x00", 1)[0] if isinstance(msg.param_id, str) else ""
            if name == self.profile.capacity_param and msg.param_value > 0:
                t.capacity_mah = float(msg.param_value)
            elif name in (*self.profile.limit_params, self.profile.jerk_param) and (
                msg.param_value > 0
            ):
                t.limits[name] = float(msg.param_value)
        elif kind == "COMMAND_ACK":
            self._acks[int(msg.command)] = int(msg.result)

    def alive(self, now: float) -> bool:
        return self.t.heartbeat_at is not None and now - self.t.heartbeat_at < HEARTBEAT_TIMEOUT_S

    def not_ready(self, since: float = -math.inf) -> str | None:
        """What the autopilot still lacks before it will arm (None: ready). ArduCopter gives a
        3-D fix within a second of boot, but refuses to arm ("Arm: Need Position Estimate",
        "AHRS: waiting for home") until its EKF fuses GPS, about 40 s later. The EKF's report
        must be newer than ``since`` (the launch): one from before a reboot (a battery swap)
        says nothing about the EKF now."""
        t = self.t
        if t.fix_type < FIX_3D:
            return f"a 3-D GPS fix (fix type {t.fix_type})"
        if t.position is None:
            return "a position"
        if self.profile.ekf_report:
            flags = t.ekf_flags
            heard = t.seen.get(M.MAVLINK_MSG_ID_EKF_STATUS_REPORT)
            if flags is None or heard is None or heard <= since:
                return "the EKF's status (EKF_STATUS_REPORT)"
            if not flags & EKF_POSITION or flags & EKF_NO_POSITION:
                return f"the EKF's position estimate (EKF flags {flags:#x})"
            if t.home_amsl is None:
                return "its home position"
        return None

    @property
    def in_guided(self) -> bool:
        return self.t.custom_mode == self.profile.guided_mode

    @property
    def in_land(self) -> bool:
        return self.t.custom_mode == self.profile.land_mode

    @property
    def on_ground(self) -> bool:
        """Disarmed, and on the ground if the autopilot reports a landed state."""
        ls = self.t.landed_state
        return not self.t.armed and (ls is None or ls in (M.MAV_LANDED_STATE_ON_GROUND, 0))

    def limits(self) -> Limits:
        """The reference's limits: the autopilot's own speed and acceleration parameters once
        read (the autopilot caps what it flies by them anyway), cautious defaults until then."""
        got, p, d = self.t.limits, self.profile, Limits()

        def read(name: str, fallback: float, scale: float = p.limit_scale) -> float:
            return got[name] / scale if name in got else fallback

        h, up, dn, acc = p.limit_params
        return Limits(
            speed_h=read(h, d.speed_h), speed_up=read(up, d.speed_up),
            speed_dn=read(dn, d.speed_dn), accel=read(acc, d.accel),
            jerk=read(p.jerk_param, d.jerk, 1.0),
        )  # fmt: skip

    # ------------------------------------------------------------------------ commands
    def command(self, cmd: int, *params: float, now: float) -> None:
        """Send COMMAND_LONG ``cmd`` (param1..7, missing ones 0); forgets its previous ACK."""
        _, attempts = self._sent.get(cmd, (now, 0))
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self._acks.pop(cmd, None)
        self._sent[cmd] = (now, attempts + 1)
        self._send(
            M.MAVLink_command_long_message(
                self.sysid, AUTOPILOT_COMPID, cmd, min(attempts, 255), *p
            )
        )

    def ack(self, cmd: int) -> int | None:
        return self._acks.get(cmd)

    def since_sent(self, cmd: int, now: float) -> float:
        sent = self._sent.get(cmd)
        return math.inf if sent is None else now - sent[0]

    def attempts(self, cmd: int) -> int:
        sent = self._sent.get(cmd)
        return 0 if sent is None else sent[1]

    def reset(self, cmd: int) -> None:
        self._sent.pop(cmd, None)
        self._acks.pop(cmd, None)

    def set_mode(self, mode: int, now: float) -> None:
        self.command(M.MAV_CMD_DO_SET_MODE, *self.profile.mode_params(mode), now=now)

    def arm(self, now: float, arm: bool = True) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, now=now)

    def takeoff(self, rel_alt: float, now: float) -> None:
        alt = rel_alt
        if self.profile.takeoff_amsl:
            alt = (self.t.home_amsl or 0.0) + rel_alt
        nan = math.nan
        self.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, alt, now=now)

    def land(self, now: float) -> None:
        nan = math.nan
        self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan, now=now)

    def setpoint(self, sp: Setpoint, now: float) -> None:
        """A position target with velocity and acceleration feed-forward (north, east, down);
        altitude relative to the autopilot's home."""
        p, (vn, ve, vd), (an, ae, ad) = sp.position, sp.velocity_ned, sp.accel_ned
        msg = M.MAVLink_set_position_target_global_int_message(
            self._boot_ms(now), self.sysid, AUTOPILOT_COMPID, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            POSITION_VELOCITY_ACCEL, round(p.lat * 1e7), round(p.lon * 1e7), float(p.alt),
            vn, ve, vd, an, ae, ad, 0, 0,
        )  # fmt: skip
        self._send(msg)

    # ------------------------------------------------------------------- housekeeping
    def keep_streams(self, now: float) -> None:
        """Ask for the messages the agent needs (again, if one has gone stale), and for the
        battery capacity and the speed limits until they are known."""
        if now - self._streams_at < STREAM_CHECK_S:
            return
        first = self._streams_at == -math.inf
        self._streams_at = now
        for msgid, interval in STREAMS.items():
            last = self.t.seen.get(msgid)
            if first or last is None or now - last > STREAM_STALE_S:
                msg = M.MAVLink_command_long_message(
                    self.sysid, AUTOPILOT_COMPID, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                    float(msgid), float(interval), 0, 0, 0, 0, 0,
                )  # fmt: skip
                self._send(msg)
        if self._param_asks >= 5:
            return
        limits = (*self.profile.limit_params, self.profile.jerk_param)
        wanted = [name for name in limits if name not in self.t.limits]
        if self.t.capacity_mah is None:
            wanted.append(self.profile.capacity_param)
        if wanted:
            self._param_asks += 1
        for name in wanted:
            self._send(
                M.MAVLink_param_request_read_message(
                    self.sysid, AUTOPILOT_COMPID, name.encode(), -1
                )
            )

    def _boot_ms(self, now: float) -> int:
        return int((now - self._boot) * 1000) & 0xFFFFFFFF
