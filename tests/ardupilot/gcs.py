"""Another ground station flying one autopilot by hand (pymavlink): ArduCopter SITL or the
stand-in, the same calls. Every wait is bounded and reads what arrives (never a bare sleep: the
stand-in runs faster than the wall clock, and a full socket buffer drops the answers awaited).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

LAND, GUIDED = 9, 4
M_PER_DEG = 111_320.0


class Gcs:
    """Another ground station's link, flying the drone by hand (pymavlink)."""

    def __init__(self, url: str) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=250, source_component=190)
        self.texts: list[str] = []

    def close(self) -> None:
        self.m.close()

    def wait(self, what: str, test: Callable[[Any], bool], timeout: float = 120.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.m.mav.heartbeat_send(6, 8, 0, 0, 0)  # (the stand-in learns where we are)
            msg = self.m.recv_match(blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != 1:
                continue
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(str(msg.text))
            if test(msg):
                return msg
        raise AssertionError(f"timed out waiting for {what}; texts: {self.texts[-8:]}")

    def drain(self, seconds: float) -> None:
        """Read (and keep the texts of) what arrives for ``seconds``."""
        end = time.monotonic() + seconds
        with contextlib.suppress(AssertionError):
            self.wait("nothing", lambda m: False, timeout=max(0.0, end - time.monotonic()))

    def command(self, cmd: int, *params: float) -> int:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.m.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.wait(f"the ack of {cmd}", lambda m: m.get_type() == "COMMAND_ACK"
                        and m.command == cmd, timeout=10)  # fmt: skip
        return int(ack.result)

    def take_off(self, alt: float) -> None:
        self.wait("the autopilot", lambda m: m.get_type() == "HEARTBEAT")
        # positions only, and few: the stand-in runs several times faster than the wall clock,
        # and a full socket buffer would drop the very answers awaited
        self.m.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 2, 1)
        deadline = time.monotonic() + 180
        while True:  # the EKF is ready some 30 simulated seconds after boot
            self.m.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
            if self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                # at once: ArduCopter disarms after DISARM_DELAY on the ground
                assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == 0
                break
            assert time.monotonic() < deadline, f"never armed: {self.texts[-5:]}"
            self.drain(1.0)
        self.wait(f"{alt:g} m", lambda m: m.get_type() == "GLOBAL_POSITION_INT"
                  and m.relative_alt > (alt - 1.5) * 1000)  # fmt: skip

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter and wait for the autopilot to give it back."""
        for _ in range(5):
            self.m.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
            with contextlib.suppress(AssertionError):
                self.wait(f"{name} = {value:g}", lambda m: m.get_type() == "PARAM_VALUE"
                          and m.param_id == name and abs(m.param_value - value) < 1e-3,
                          timeout=3)  # fmt: skip
                return
        raise AssertionError(f"{name} was not set to {value:g}")

    def mode(self) -> Any:
        """The autopilot's next HEARTBEAT."""
        return self.wait("a heartbeat", lambda m: m.get_type() == "HEARTBEAT"
                         and m.get_srcComponent() == 1)  # fmt: skip

    def lands_straight_down(self) -> Any:
        """Wait for LAND, then for the disarm on the ground; the landing must go down, not
        across (under 3 m sideways). Returns the position where it landed."""
        self.wait("LAND", lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                  and m.custom_mode == LAND)  # fmt: skip
        at = self.wait("a position", lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        down = self.wait("disarmed on the ground", lambda m: m.get_type() == "HEARTBEAT"
                         and m.get_srcComponent() == 1
                         and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)  # fmt: skip
        assert down.custom_mode == LAND
        end = self.wait("a position", lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        north = (end.lat - at.lat) / 1e7 * M_PER_DEG
        east = (end.lon - at.lon) / 1e7 * M_PER_DEG * math.cos(math.radians(at.lat / 1e7))
        drift = math.hypot(north, east)
        assert drift < 3.0, f"the landing went {drift:.1f} m sideways"
        assert end.relative_alt < 1000
        return end
