"""A tiny test-side OCU: one pymavlink GCS link to one vehicle, recording everything it hears.

It sets the agent's parameters, pushes and reads back the waypoint table with the mission
protocol (spec timeouts: 1.5 s for the first request, 250 ms per item, retries), sends the
agent's commands and keeps a time-stamped record of every message for the assertions. Every
wait is bounded.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

AGENT = M.MAV_COMP_ID_ONBOARD_COMPUTER
COUNT_TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5


@dataclass(frozen=True, slots=True)
class Heard:
    t: float  #: wall time of arrival
    msg: Any


def sign(mav: Any, key: bytes, *, link_id: int = 0) -> None:
    """Make a pymavlink codec sign what it sends and accept only what is signed with ``key``."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
    mav.signing.allow_unsigned_callback = lambda _mav, _msgid: False
    mav.robust_parsing = True  # a refused frame is BAD_DATA, not the end of its datagram


class TinyOcu:
    """GCS (sysid 255, compid 190) on ``udpout:127.0.0.1:port``; reads on a thread. With
    ``key`` it signs everything and hears only what is signed with that key."""

    def __init__(
        self, port: int, target: int, *, sysid: int = 255, key: bytes | None = None
    ) -> None:
        self.target = target
        self.m = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190
        )
        self.mav = M.MAVLink(self.m, srcSystem=sysid, srcComponent=190)
        if key is not None:
            sign(self.mav, key)
        self.heard: list[Heard] = []
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.heartbeat()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.m.close()

    def send(self, msg: Any) -> None:
        with self._send_lock:
            self.mav.send(msg)

    def heartbeat(self) -> None:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def _read(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            now = time.time()
            if now - last_hb > 0.5:
                last_hb = now
                self.heartbeat()
            if not self.m.select(0.02):
                continue
            try:
                data = self.m.recv(65536)
            except OSError:
                continue
            if not data:
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except M.MAVError:
                continue
            now = time.time()
            with self._cv:
                self.heard.extend(Heard(now, m) for m in msgs if m.get_type() != "BAD_DATA")
                self._cv.notify_all()

    # ---------------------------------------------------------------------------- query
    def mark(self) -> int:
        with self._cv:
            return len(self.heard)

    def expect(
        self,
        kind: str | Sequence[str],
        *,
        since: int,
        timeout: float,
        comp: int | None = AGENT,
        cond: Callable[[Any], bool] | None = None,
    ) -> tuple[int, Any] | None:
        """The first message of ``kind`` from (target, comp) heard at index >= ``since``."""
        kinds = {kind} if isinstance(kind, str) else set(kind)
        deadline = time.monotonic() + timeout
        i = since
        with self._cv:
            while True:
                while i < len(self.heard):
                    m = self.heard[i].msg
                    i += 1
                    if m.get_type() not in kinds or m.get_srcSystem() != self.target:
                        continue
                    if comp is not None and m.get_srcComponent() != comp:
                        continue
                    if cond is None or cond(m):
                        return i, m
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(min(left, 0.1))

    def messages(self, kind: str, comp: int | None = AGENT) -> list[Heard]:
        with self._cv:
            return [
                h for h in self.heard
                if h.msg.get_type() == kind and h.msg.get_srcSystem() == self.target
                and (comp is None or h.msg.get_srcComponent() == comp)
            ]  # fmt: skip

    def agent_state(self, timeout: float = 3.0) -> int | None:
        got = self.expect("HEARTBEAT", since=self.mark(), timeout=timeout)
        return None if got is None else int(got[1].custom_mode)

    def wait_state(self, states: set[int], timeout: float) -> int | None:
        got = self.expect(
            "HEARTBEAT", since=self.mark(), timeout=timeout, cond=lambda h: h.custom_mode in states
        )
        return None if got is None else int(got[1].custom_mode)

    def named(self, name: str, timeout: float = 3.0) -> float | None:
        """The agent's value of ``name`` now: the agent sends its report's values when they
        change, so (as an OCU that wants them all at once) ask for the whole report first."""
        since = self.mark()
        self.send(M.MAVLink_command_long_message(
            self.target, AGENT, M.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0
        ))  # fmt: skip
        got = self.expect(
            ["NAMED_VALUE_INT", "NAMED_VALUE_FLOAT"], since=since, timeout=timeout,
            cond=lambda m: m.name == name,
        )  # fmt: skip
        return None if got is None else float(got[1].value)

    # --------------------------------------------------------------------------- params
    def set_param(self, name: str, value: float, timeout: float = 1.0) -> float | None:
        """PARAM_SET with retries; the value of the PARAM_VALUE echo (None: no echo)."""
        for _ in range(3):
            since = self.mark()
            self.send(M.MAVLink_param_set_message(
                self.target, AGENT, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32
            ))  # fmt: skip
            got = self.expect("PARAM_VALUE", since=since, timeout=timeout,
                              cond=lambda p: p.param_id == name)  # fmt: skip
            if got is not None:
                return float(got[1].param_value)
        return None

    def get_param(self, name: str, timeout: float = 1.0) -> float | None:
        since = self.mark()
        self.send(M.MAVLink_param_request_read_message(self.target, AGENT, name.encode(), -1))
        got = self.expect("PARAM_VALUE", since=since, timeout=timeout,
                          cond=lambda p: p.param_id == name)  # fmt: skip
        return None if got is None else float(got[1].param_value)

    def configure(self, **values: float) -> None:
        for name, value in values.items():
            echo = self.set_param(name, value)
            assert echo == value, f"{name}: set {value}, echo {echo}"

    # -------------------------------------------------------------------------- mission
    def upload(self, items: Sequence[Any]) -> int | None:
        """Mission upload to compid 191; the final MISSION_ACK type (None: gave up)."""
        since = self.mark()
        self.send(M.MAVLink_mission_count_message(self.target, AGENT, len(items), 0))
        timeout, tries, last = COUNT_TIMEOUT_S, 0, -1
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            got = self.expect(["MISSION_REQUEST_INT", "MISSION_ACK"], since=since, timeout=timeout)
            if got is None:
                tries += 1
                if tries > RETRIES:
                    return None
                if last < 0:
                    self.send(M.MAVLink_mission_count_message(self.target, AGENT, len(items), 0))
                else:
                    self.send(items[last])
                continue
            since, msg = got
            if msg.get_type() == "MISSION_ACK":
                if msg.type == M.MAV_MISSION_INVALID_SEQUENCE:
                    continue
                return int(msg.type)
            tries, timeout, last = 0, ITEM_TIMEOUT_S * 4, int(msg.seq)
            self.send(items[last])
        return None

    def download(self) -> list[Any] | None:
        count = None
        for _ in range(RETRIES):
            since = self.mark()
            self.send(M.MAVLink_mission_request_list_message(self.target, AGENT, 0))
            got = self.expect("MISSION_COUNT", since=since, timeout=COUNT_TIMEOUT_S)
            if got is not None:
                count = int(got[1].count)
                break
        if count is None:
            return None
        items: list[Any] = []
        for seq in range(count):
            for _ in range(RETRIES):
                since = self.mark()
                self.send(M.MAVLink_mission_request_int_message(self.target, AGENT, seq, 0))
                got = self.expect("MISSION_ITEM_INT", since=since, timeout=ITEM_TIMEOUT_S * 2,
                                  cond=lambda m, s=seq: m.seq == s)  # fmt: skip
                if got is not None:
                    items.append(got[1])
                    break
            else:
                return None
        self.send(M.MAVLink_mission_ack_message(self.target, AGENT, M.MAV_MISSION_ACCEPTED, 0))
        return items

    # ------------------------------------------------------------------------- commands
    def command(
        self, cmd: int, *params: float, timeout: float = 1.0, comp: int = AGENT
    ) -> int | None:
        """COMMAND_LONG with retries (confirmation 0, 1, 2); the ACK result or None."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for attempt in range(3):
            since = self.mark()
            self.send(M.MAVLink_command_long_message(self.target, comp, cmd, attempt, *p))
            got = self.expect("COMMAND_ACK", since=since, timeout=timeout, comp=comp,
                              cond=lambda a: a.command == cmd)  # fmt: skip
            if got is not None:
                return int(got[1].result)
        return None

    def request_interval(self, msgid: int, interval_us: int) -> int | None:
        return self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval_us, comp=1)
