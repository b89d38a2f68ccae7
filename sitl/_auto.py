"""AUTO mode: fly the stored mission item by item (ArduCopter semantics).

Supported: NAV_WAYPOINT (hold time in param1), NAV_SPLINE_WAYPOINT (flown straight),
NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_JUMP
(repeat count in param2, -1 = forever), DO_CHANGE_SPEED. Other DO_/CONDITION_ items are
skipped. Each finished NAV item sends MISSION_ITEM_REACHED; MISSION_CURRENT is sent whenever
the current item changes. Latitude/longitude 0 means "here". At the end the vehicle holds
position (or disarms, if it landed).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._mission import MISSION, MissionItem

if TYPE_CHECKING:
    from sitl._vehicle import Vehicle

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_SPLINE_WAYPOINT = 82
DO_JUMP = 177
DO_CHANGE_SPEED = 178
NAV_COMMANDS = {16, 17, 18, 19, 20, 21, 22, 31, 82, 93}
MAX_DO_PER_STEP = 64

STATE_NO_MISSION = mavlink.MISSION_STATE_NO_MISSION
STATE_NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
STATE_ACTIVE = mavlink.MISSION_STATE_ACTIVE
STATE_PAUSED = mavlink.MISSION_STATE_PAUSED
STATE_COMPLETE = mavlink.MISSION_STATE_COMPLETE


class MissionRunner:
    """Executes the MISSION plan of vehicle ``v`` while it is in AUTO."""

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.current = 0
        self.running = False
        self.complete = False
        self._jumps: dict[int, int] = {}

    @property
    def items(self) -> list[MissionItem]:
        return self.v.mission.plans[MISSION]

    def state(self) -> int:
        if len(self.items) <= 1:
            return int(STATE_NO_MISSION)
        if self.complete:
            return int(STATE_COMPLETE)
        if self.running:
            return int(STATE_ACTIVE)
        return int(STATE_PAUSED if self.current > 1 else STATE_NOT_STARTED)

    def can_start(self) -> bool:
        """ArduCopter refuses AUTO without a mission, or armed on the ground w/o takeoff."""
        if len(self.items) <= 1:
            self.v.statustext(
                mavlink.MAV_SEVERITY_WARNING, "Mode change to AUTO failed: no mission"
            )
            return False
        fl = self.v.flight
        if fl.armed and not fl.airborne and not self._starts_with_takeoff():
            self.v.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Auto: Missing Takeoff Cmd")
            return False
        return True

    def _starts_with_takeoff(self) -> bool:
        for item in self.items[max(self.current, 1) :]:
            if item.command in NAV_COMMANDS:
                return item.command == NAV_TAKEOFF
        return False

    # ---------------------------------------------------------------------- control
    def start(self) -> None:
        if self.complete or self.current < 1 or self.current >= len(self.items):
            self.current = 1
            self._jumps.clear()
        self.complete = False
        self.running = True
        self._execute(self.current)

    def stop(self) -> None:
        self.running = False

    def on_disarmed(self) -> None:
        if self.running:
            self.running = False
            self.v.send_mission_current()

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(len(self.items), 1):
            return False
        self.current = max(seq, 1) if len(self.items) > 1 else 0
        self.complete = False
        self._jumps.clear()
        if self.running:
            self._execute(self.current)
        else:
            self.v.send_mission_current()
        return True

    def mission_changed(self) -> None:
        self._jumps.clear()
        if self.current >= len(self.items):
            self.current = 1 if len(self.items) > 1 else 0
            if self.running:
                self._finish()
        self.v.send_mission_current()

    # --------------------------------------------------------------------- execution
    def _execute(self, seq: int) -> None:
        items = self.items
        for _ in range(MAX_DO_PER_STEP):
            if seq >= len(items):
                self._finish()
                return
            item = items[seq]
            if item.command == DO_JUMP:
                seq = self._jump(seq, item)
                continue
            if item.command == DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self.v.fleet.kin.speed_cmd[self.v.i] = item.param2
                seq += 1
                continue
            if item.command not in NAV_COMMANDS:
                seq += 1
                continue
            self.current = seq
            self.v.send_mission_current()
            self._start_nav(item)
            return
        self.current = seq  # too many DO items in a row: resume next step
        self.v.flight.start_timer(0.0, lambda: self._execute(seq))

    def _jump(self, seq: int, item: MissionItem) -> int:
        target = int(item.param1)
        repeat = int(item.param2)
        if repeat < 0:
            return target
        left = self._jumps.get(seq, repeat)
        if left > 0:
            self._jumps[seq] = left - 1
            return target
        return seq + 1

    def _finish(self) -> None:
        self.running = False
        self.complete = True
        fl = self.v.flight
        fl.hold()
        if fl.armed and not fl.airborne:
            fl.disarm(force=True, reason="mission end")
        self.v.send_mission_current()

    def _reached(self, seq: int) -> None:
        if not self.running or seq != self.current:
            return
        self.v.send(mavlink.MAVLink_mission_item_reached_message(seq))
        self._execute(seq + 1)

    def _target(self, item: MissionItem) -> tuple[float, float, float]:
        """Local (n, e, up) of a nav item; lat/lon 0 = current position."""
        fl = self.v.flight
        lat, lon, alt = fl.estimated_position()
        if item.x != 0 or item.y != 0:
            lat, lon = item.x * 1e-7, item.y * 1e-7
        amsl = item.z if item.frame in (0, 5) else fl.home_alt() + item.z  # 0/5: AMSL
        if item.command == NAV_LAND:
            amsl = alt
        return fl.local_of(lat, lon, amsl)

    def _start_nav(self, item: MissionItem) -> None:
        fl = self.v.flight
        seq = item.seq
        radius = max(self.v.params["WPNAV_RADIUS"] / 100.0, 0.5)
        if item.command == NAV_TAKEOFF:
            rel = item.z if item.frame not in (0, 5) else item.z - fl.home_alt()
            if not fl.airborne:
                if fl.takeoff(rel, done=lambda: self._reached(seq), auto=True) != 0:
                    self.running = False
                return
            n, e, here_up = fl.here()
            up = fl.relative_to_local_up(rel)
            if here_up >= up - 0.5:
                self._reached(seq)
                return
            fl.fly_to_local(n, e, up, radius=0.5, arrive=lambda: self._reached(seq), vertical=True)
            return
        if not fl.airborne:
            self.running = False  # cannot fly a nav item from the ground
            return
        if item.command == NAV_RETURN_TO_LAUNCH:
            fl.start_rtl(done=lambda: self._landed(seq))
            return
        n, e, u = self._target(item)
        if item.command == NAV_LAND:
            if item.x == 0 and item.y == 0:
                fl.descend_and_land(lambda: self._landed(seq))
                return
            fl.fly_to_local(
                n, e, fl.here()[2], radius=0.5,
                arrive=lambda: fl.descend_and_land(lambda: self._landed(seq), over=(n, e)),
            )  # fmt: skip
            return
        hold = 0.0
        if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME):
            hold = max(item.param1, 0.0)
        if item.command == NAV_LOITER_UNLIM:
            fl.fly_to_local(n, e, u)
            fl.reports_target = True
            return

        def arrived() -> None:
            if hold > 0:
                fl.start_timer(hold, lambda: self._reached(seq))
            else:
                self._reached(seq)

        fl.fly_to_local(n, e, u, radius=radius, arrive=arrived)
        fl.reports_target = True  # POSITION_TARGET_GLOBAL_INT: the waypoint

    def _landed(self, seq: int) -> None:
        fl = self.v.flight
        if self.running and seq == self.current:
            self.v.send(mavlink.MAVLink_mission_item_reached_message(seq))
        fl.disarm(force=True, reason="mission land")
        self.running = False
        self.complete = True
        self.v.send_mission_current()
