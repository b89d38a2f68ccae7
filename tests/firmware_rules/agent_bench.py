"""A test-side far end for an agent on ``udpin``: its "autopilot" and anyone else.

The agent (``python -m firmware_rules --autopilot udpin:127.0.0.1:P``) answers whoever sent it
the last datagram; here that is always this one socket, so any number of MAVLink identities
(codecs, signed with any key or none) can talk to it through one UDP port and hear everything
it says. Used where a test must put exact frames in front of the agent: signing (a third party
reaching the agent directly) and the mission server (stale items of an earlier upload).
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agent_ocu import AGENT, sign
from pymavlink.dialects.v20 import ardupilotmega as M

SYSID = 7


@dataclass(frozen=True, slots=True)
class Heard:
    t: float
    msg: Any


class Bench:
    """The far end of an agent listening on ``udpin:127.0.0.1:port``: one UDP socket that
    plays its autopilot (system 7, HEARTBEAT at 10 Hz, signed with ``key`` if given) and lets
    anyone inject frames as whoever they like, signed with any key or none. It hears (and
    checks with the key) everything the agent sends."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.rx = self.codec(0, 0, key)
        self.autopilot = self.codec(SYSID, 1, key)
        self.heard: list[Heard] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @staticmethod
    def codec(sysid: int, compid: int, key: bytes | None, *, stamp: int | None = None) -> Any:
        mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.robust_parsing = True
        if key is not None:
            sign(mav, key)
            if stamp is not None:
                mav.signing.timestamp = stamp
        return mav

    def send(self, mav: Any, msg: Any) -> None:
        with self._lock:
            buf = msg.pack(mav)
            mav.seq = (mav.seq + 1) & 0xFF
            self.sock.sendto(buf, self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.1
                self.send(self.autopilot, M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                    M.MAV_STATE_STANDBY, 3,
                ))  # fmt: skip
            if not select.select([self.sock], [], [], 0.02)[0]:
                continue
            data = self.sock.recv(65536)
            msgs = self.rx.parse_buffer(data) or []
            now = time.time()
            with self._lock:
                self.heard += [Heard(now, m) for m in msgs if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    # ------------------------------------------------------------------------- queries
    def mark(self) -> int:
        with self._lock:
            return len(self.heard)

    def since(self, mark: int, kind: str) -> list[Any]:
        with self._lock:
            return [h.msg for h in self.heard[mark:] if h.msg.get_type() == kind]

    def expect(
        self, kind: str, mark: int, timeout: float, cond: Callable[[Any], bool] = lambda m: True
    ) -> Any | None:
        deadline = time.monotonic() + timeout
        while True:
            got = [m for m in self.since(mark, kind) if m.get_srcComponent() == AGENT and cond(m)]
            if got:
                return got[0]
            if time.monotonic() > deadline:
                return None
            time.sleep(0.02)

    def state(self) -> int | None:
        hb = self.expect("HEARTBEAT", self.mark(), 3.0)
        return None if hb is None else int(hb.custom_mode)

    def param(self, gcs: Any, name: str) -> float | None:
        mark = self.mark()
        self.send(gcs, M.MAVLink_param_request_read_message(SYSID, AGENT, name.encode(), -1))
        pv = self.expect("PARAM_VALUE", mark, 1.0, lambda p: p.param_id == name)
        return None if pv is None else float(pv.param_value)

    def set_param(self, mav: Any, name: str, value: float) -> None:
        self.send(mav, M.MAVLink_param_set_message(
            SYSID, AGENT, name.encode(), value, M.MAV_PARAM_TYPE_REAL32
        ))  # fmt: skip

    def command(self, mav: Any, cmd: int) -> None:
        self.send(mav, M.MAVLink_command_long_message(SYSID, AGENT, cmd, 0, 0, 0, 0, 0, 0, 0, 0))

    def acks(self, mark: int, cmd: int) -> list[Any]:
        return [a for a in self.since(mark, "COMMAND_ACK") if a.command == cmd]

    def upload(
        self, gcs: Any, items: list[Any], answer: Callable[[int], list[Any]] | None = None
    ) -> int | None:
        """A mission upload with no loss: each request answered once, by ``items[seq]`` or by
        the frames ``answer(seq)`` returns; the final MISSION_ACK type (None: none in 10 s).
        MISSION_ACK INVALID_SEQUENCE does not end it (the server goes on)."""
        mark = self.mark()
        self.send(gcs, M.MAVLink_mission_count_message(SYSID, AGENT, len(items), 0))
        deadline = time.monotonic() + 10.0
        answered = -1
        while time.monotonic() < deadline:
            for m in self.since(mark, "MISSION_REQUEST_INT"):
                if m.seq > answered:
                    answered = m.seq
                    for frame in answer(m.seq) if answer else [items[m.seq]]:
                        self.send(gcs, frame)
            acks = [
                a for a in self.since(mark, "MISSION_ACK")
                if a.type != M.MAV_MISSION_INVALID_SEQUENCE
            ]  # fmt: skip
            if acks:
                return int(acks[0].type)
            time.sleep(0.01)
        return None

    def download(self, gcs: Any) -> list[tuple[int, int, int, float]] | None:
        """Read the table back: (seq, x, y, z) of every item (None: no answer)."""
        mark = self.mark()
        self.send(gcs, M.MAVLink_mission_request_list_message(SYSID, AGENT, 0))
        count = self.expect("MISSION_COUNT", mark, 1.0)
        if count is None:
            return None
        out = []
        for seq in range(count.count):
            mark = self.mark()
            self.send(gcs, M.MAVLink_mission_request_int_message(SYSID, AGENT, seq, 0))
            it = self.expect("MISSION_ITEM_INT", mark, 1.0, lambda m, s=seq: m.seq == s)
            if it is None:
                return None
            out.append((int(it.seq), int(it.x), int(it.y), float(it.z)))
        self.send(gcs, M.MAVLink_mission_ack_message(SYSID, AGENT, M.MAV_MISSION_ACCEPTED, 0))
        return out


def unknown_frame(sysid: int, compid: int) -> bytes:
    """An unsigned MAVLink 2 frame of message id 60000, which the dialect does not know."""
    payload = b"\x01\x02\x03\x04"
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, sysid, compid, 60000 & 0xFFFF,
                         60000 >> 16)  # fmt: skip
    return header + payload + b"\x00\x00"
