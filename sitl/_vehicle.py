"""One simulated ArduCopter: identity, links, routing and message handling.

The numeric state lives in the shared :class:`~sitl._fleet.Fleet` arrays at row ``i``; this
object holds the discrete state (mode, home, parameters, plans) and speaks MAVLink. Messages
addressed elsewhere are forwarded between its links as ArduPilot routes them; messages for
its autopilot (compid 1), broadcasts, and messages for a component of this system that no
link has heard from are handled here (:mod:`sitl._router`); replies go back on the link the
request came in.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._auto import MissionRunner
from sitl._commands import Command, execute
from sitl._config import VehicleConfig
from sitl._failsafe import Failsafes
from sitl._fence import Fence
from sitl._fleet import Fleet
from sitl._flight import Flight, Mode
from sitl._link import Channel
from sitl._mission import FENCE, MISSION, MissionItem, MissionServer
from sitl._params import Params, default_specs, param_name
from sitl._router import Router
from sitl._streams import Streams
from sitl._telemetry import BUILDERS, STREAM_BUILDERS

M = mavlink
AUTOPILOT_COMPID = 1
log = logging.getLogger("sitl.vehicle")

_RELATIVE = {3, 6, 10, 11}
_TERRAIN = {10, 11}  # ArduCopter's posvel controller refuses terrain altitudes
_ABSOLUTE = {0, 5}


class Clock(Protocol):
    @property
    def now(self) -> float: ...


class Vehicle:
    """Vehicle ``i`` of the fleet, with MAVLink system id ``config.sysid``."""

    def __init__(
        self,
        i: int,
        config: VehicleConfig,
        *,
        fleet: Fleet,
        streams: Streams,
        clock: Clock,
        speedup: float,
        on_mission_busy: Callable[[Vehicle, bool], None] | None = None,
        on_fence: Callable[[Vehicle, bool], None] | None = None,
    ) -> None:
        self.i = i
        self.config = config
        self.sysid = config.sysid
        self.fleet = fleet
        self.streams = streams
        self._clock = clock
        self.channels: list[Channel] = []
        self.router: Router[Channel] = Router(self.sysid, AUTOPILOT_COMPID)
        self.fence = Fence(self)
        self.failsafes = Failsafes(self)
        self._on_fence = on_fence  #: told when FENCE_ENABLE turns the fence on or off
        self.params = Params(default_specs(), self._param_changed)
        self._init_params(config, speedup)
        self.flight = Flight(self)
        self.runner = MissionRunner(self)
        self.mission = MissionServer(
            reply=self.send,
            clock=lambda: self._clock.now,
            home_item=self._home_item,
            current_seq=lambda: self.runner.current,
            on_change=self._plan_changed,
            running=lambda: self.runner.running,
            text=self.statustext,
            on_busy=None if on_mission_busy is None else lambda _, on: on_mission_busy(self, on),
        )
        self._reboot_pending = False
        self.forwarded = 0

    def _init_params(self, c: VehicleConfig, speedup: float) -> None:
        p = self.params
        p.init("SYSID_THISMAV", c.sysid)
        p.init("WPNAV_SPEED", c.speed_h * 100)
        p.init("WPNAV_SPEED_UP", c.speed_up * 100)
        p.init("WPNAV_SPEED_DN", c.speed_dn * 100)
        p.init("WPNAV_ACCEL", c.accel * 100)
        p.init("BATT_CAPACITY", round(self.fleet.batt.capacity_mah(self.i)))
        p.init("BATT_LOW_VOLT", 3.5 * c.battery_cells)
        p.init("BATT_CRT_VOLT", 3.4 * c.battery_cells)
        p.init("SIM_SPEEDUP", speedup)
        p.init("SIM_WIND_SPD", c.wind_speed)
        p.init("SIM_WIND_DIR", c.wind_dir)
        p.init("SIM_WIND_TURB", c.wind_gust)
        p.init("SIM_GPS_NOISE", c.gps_noise_m)

    @property
    def now(self) -> float:
        return self._clock.now

    @property
    def alive(self) -> bool:
        return bool(self.fleet.alive[self.i])

    # ------------------------------------------------------------------------- output
    def send(self, msg: mavlink.MAVLink_message, ch: Channel | None = None) -> None:
        if not self.fleet.alive[self.i]:
            return
        if ch is not None:
            ch.send(msg)
            return
        for c in self.channels:
            c.send(msg)

    def send_built(self, msgid: int, ch: Channel | None = None) -> None:
        builder = BUILDERS.get(msgid)
        msg = builder(self) if builder is not None else None
        if msg is not None:
            self.send(msg, ch)

    def send_stream(self, k: int, ch: Channel) -> None:
        """Stream message ``k`` (:data:`sitl._streams.STREAM_IDS`) on one link."""
        msg = STREAM_BUILDERS[k](self)
        if msg is not None:
            self.send(msg, ch)

    def send_heartbeat(self) -> None:
        self.send_built(M.MAVLINK_MSG_ID_HEARTBEAT)

    def send_home(self) -> None:
        self.send_built(M.MAVLINK_MSG_ID_HOME_POSITION)

    def send_mission_current(self) -> None:
        self.send_built(M.MAVLINK_MSG_ID_MISSION_CURRENT)

    def statustext(self, severity: int, text: str) -> None:
        self.send(M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))

    # -------------------------------------------------------------------------- input
    def on_message(self, msg: mavlink.MAVLink_message, ch: Channel, frame: bytes) -> None:
        """Route and handle one decoded message that arrived on ``ch``."""
        if not self.fleet.alive[self.i]:
            return
        self.router.learn(msg.get_srcSystem(), msg.get_srcComponent(), ch)
        tsys = getattr(msg, "target_system", -1)
        tcomp = getattr(msg, "target_component", -1)
        decision = self.router.decide(tsys, tcomp, ch)
        for out in decision.forward:
            out.transmit(frame)
            self.forwarded += 1
        if not decision.local:
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.failsafes.heard(msg.get_srcSystem(), self.now)
        handler = _HANDLERS.get(kind)
        if handler is not None:
            handler(self, msg, ch)
        elif self.mission.handle(msg, ch):
            pass
        if self._reboot_pending:
            self._reboot_pending = False
            self.reboot()

    def _command(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        cmd = Command.from_message(msg, ch)
        result = execute(self, cmd)
        self.send(
            M.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1]), ch
        )

    def _set_mode(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            ok = self.flight.set_mode(msg.custom_mode)
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED
        else:
            result = M.MAV_RESULT_DENIED
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self.send(M.MAVLink_command_ack_message(M.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, *src), ch)

    def _position_target(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        """ArduCopter's handling of the type mask: position only (GUIDED position control,
        from the stopping point), position + velocity ("posvel": the position advances at the
        velocity until the next message or GUID_TIMEOUT), velocity only (posvel from the
        current target), position + velocity + acceleration (the same, the velocity changing
        at the acceleration); acceleration-only targets are ignored, invalid mixes stop.
        No COMMAND_ACK either way. Above-terrain frames: a position is sunk below (no terrain
        data, as on ArduCopter SITL: :meth:`Flight.guided_terrain_target`), a position with a
        velocity is refused; a velocity alone ignores the frame."""
        mask = int(msg.type_mask)
        use_pos = mask & 0b111 != 0b111
        use_vel = mask & 0b111_000 != 0b111_000
        use_acc = mask & 0b111_000_000 != 0b111_000_000
        fl = self.flight
        vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        if not use_pos:
            if use_vel:
                fl.guided_velocity(vel)
            elif not use_acc and fl.mode == Mode.GUIDED and fl.airborne:
                fl.hold()  # nothing usable: ArduCopter re-initialises GUIDED (stops)
            return  # acceleration-only targets are not simulated
        frame = msg.coordinate_frame
        if frame in _TERRAIN and not use_vel and not use_acc:
            fl.guided_terrain_target()
            return
        if frame in _RELATIVE and not (use_vel and frame in _TERRAIN):
            amsl = fl.home_alt() + msg.alt
        elif frame in _ABSOLUTE:
            amsl = msg.alt
        else:
            return
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return
        if use_vel:
            acc = (float(msg.afx), float(msg.afy), float(msg.afz)) if use_acc else None
            fl.guided_posvel(lat, lon, amsl, vel, acc)
        elif not use_acc:
            fl.guided_goto(lat, lon, amsl)
        elif fl.mode == Mode.GUIDED and fl.airborne:
            fl.hold()  # position + acceleration is not a valid combination

    def _param_request_list(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        for i, _, _ in self.params.items():
            self.send(self.params.message(i), ch)

    def _param_request_read(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        i = self.params.lookup(param_name(msg.param_id), msg.param_index)
        if i is not None:
            self.send(self.params.message(i), ch)

    def _param_set(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        i = self.params.set(param_name(msg.param_id), float(msg.param_value))
        if i is not None:
            self.send(self.params.message(i))

    def _timesync(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        if msg.tc1 == 0:
            now_ns = int((self.now - float(self.fleet.boot_time[self.i])) * 1e9)
            self.send(M.MAVLink_timesync_message(now_ns, msg.ts1), ch)

    def _data_stream(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        self.streams.set_data_stream(ch.stream_row, msg.req_stream_id, hz, self.now)

    def _mission_set_current(self, msg: mavlink.MAVLink_message, ch: Channel) -> None:
        self.runner.set_current(msg.seq)
        self.send_mission_current()

    # --------------------------------------------------------------------- internals
    def _home_item(self) -> MissionItem:
        """Item 0 always reads back as home (zeros before the EKF has set it)."""
        home = self.flight.home or (0.0, 0.0, 0.0)
        return MissionItem(
            seq=0, frame=M.MAV_FRAME_GLOBAL, command=M.MAV_CMD_NAV_WAYPOINT,
            x=round(home[0] * 1e7), y=round(home[1] * 1e7), z=home[2],
        )  # fmt: skip

    def _plan_changed(self, mission_type: int) -> None:
        if mission_type == MISSION:
            self.runner.mission_changed()
        elif mission_type == FENCE:
            self.fence.load(self.mission.items(FENCE))
            self.statustext(M.MAV_SEVERITY_DEBUG, "Fence Indexed OK")

    def _param_changed(self, name: str, value: float) -> None:
        f, k, i = self.fleet, self.fleet.kin, self.i
        if name == "WPNAV_SPEED":
            k.vh[i] = value / 100.0
        elif name == "WPNAV_SPEED_UP":
            k.vup[i] = value / 100.0
        elif name == "WPNAV_SPEED_DN":
            k.vdn[i] = value / 100.0
        elif name == "WPNAV_ACCEL":
            k.acc[i] = value / 100.0
        elif name == "WPNAV_ACCEL_Z":
            k.acc_z[i] = value / 100.0
        elif name == "WPNAV_JERK":
            k.jerk[i] = value
        elif name == "ANGLE_MAX":
            k.angle_max[i] = math.radians(value / 100.0)
        elif name == "GUID_TIMEOUT":
            k.guid_timeout[i] = value
        elif name == "LAND_SPEED":
            k.land_speed[i] = value / 100.0
        elif name == "LAND_SPEED_HIGH":
            k.land_speed_high[i] = value / 100.0
        elif name == "DISARM_DELAY":
            f.disarm_delay[i] = value
        elif name in ("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"):
            p = self.params
            f.set_wind(i, p["SIM_WIND_SPD"], p["SIM_WIND_DIR"], p["SIM_WIND_TURB"])
        elif name in ("EK3_DRAG_BCOEF_X", "EK3_DRAG_BCOEF_Y", "EK3_DRAG_MCOEF"):
            p = self.params  # NavEKF3 estimates wind only with a drag model (SampleDragData)
            k.wind_fusion[i] = (
                p["EK3_DRAG_BCOEF_X"] > 1.0
                or p["EK3_DRAG_BCOEF_Y"] > 1.0
                or p["EK3_DRAG_MCOEF"] > 0.001
            )
        elif name == "SIM_GPS_NOISE":
            k.gps_sigma[i] = value
        elif name == "FENCE_ENABLE" and self._on_fence is not None:
            self._on_fence(self, value == 1)

    # ------------------------------------------------------------------ life and death
    def schedule_reboot(self) -> None:
        self._reboot_pending = True

    def kill(self) -> None:
        """Go silent and lose thrust (the airframe falls); see :meth:`reboot` to revive."""
        f = self.fleet
        f.alive[self.i] = False
        f.armed[self.i] = False
        f.kin.motors[self.i] = False

    def reboot(self) -> None:
        """Restart the autopilot where the airframe is: on the ground, disarmed, no fix yet."""
        f, i = self.fleet, self.i
        f.alive[i] = True
        f.armed[i] = False
        f.kin.motors[i] = False
        f.kin.place_on_ground(i)
        f.kin.speed_cmd[i] = 0.0
        f.boot(i, self.now)
        f.timer_at[i] = float("inf")
        self.flight = Flight(self)
        self.flight.mode = Mode.STABILIZE
        self.runner = MissionRunner(self)
        self.failsafes = Failsafes(self)
        for ch in self.channels:
            self.streams.reset(ch.stream_row, self.now)
            ch.mav.seq = 0


_HANDLERS: dict[str, Callable[[Vehicle, mavlink.MAVLink_message, Channel], None]] = {
    "COMMAND_LONG": Vehicle._command,
    "COMMAND_INT": Vehicle._command,
    "SET_MODE": Vehicle._set_mode,
    "SET_POSITION_TARGET_GLOBAL_INT": Vehicle._position_target,
    "PARAM_REQUEST_LIST": Vehicle._param_request_list,
    "PARAM_REQUEST_READ": Vehicle._param_request_read,
    "PARAM_SET": Vehicle._param_set,
    "TIMESYNC": Vehicle._timesync,
    "REQUEST_DATA_STREAM": Vehicle._data_stream,
    "MISSION_SET_CURRENT": Vehicle._mission_set_current,
}
