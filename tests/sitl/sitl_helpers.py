"""Test helpers for the SITL suite: a small pymavlink GCS, the mission protocol client, the
``python -m sitl`` subprocess and the JSON control channel. Every wait is bounded in time."""

from __future__ import annotations

import collections
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

REPO = Path(__file__).resolve().parents[2]
HOME = "47.397742,8.545594,488"
#: a start-up in 2 simulated seconds instead of ArduCopter's ~41 (for tests about other things)
FAST_START = {"gps_fix_delay": 1.0, "ekf_origin_delay": 1.5, "ekf_delay": 2.0}
#: what the tests' ground station asks a vehicle for the first time it waits for one of these
#: (like ArduCopter, the stand-in streams nothing but HEARTBEAT until asked): Hz, simulated
ASKED_RATES = {
    "SYS_STATUS": 2.0,
    "GPS_RAW_INT": 2.0,
    "GLOBAL_POSITION_INT": 4.0,
    "MISSION_CURRENT": 2.0,
    "BATTERY_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "HOME_POSITION": 0.5,
    "EKF_STATUS_REPORT": 2.0,
}


def fast_config(path: Path, vehicles: Sequence[dict[str, Any]] = ()) -> Path:
    """A JSON config at ``path``: :data:`FAST_START` for every vehicle, plus per-vehicle
    entries; returns ``path``."""
    path.write_text(json.dumps({"defaults": FAST_START, "vehicle": list(vehicles)}))
    return path


class Gcs:
    """A pymavlink ground station talking to one UDP port (``udpout``).

    As a real client of ArduCopter must, it asks for the telemetry it waits for: the first
    :meth:`recv` of a message of :data:`ASKED_RATES` from a vehicle (``src``) sends that vehicle
    MAV_CMD_SET_MESSAGE_INTERVAL on this link first (``ask=False`` to leave it alone).
    """

    def __init__(
        self,
        port: int,
        *,
        sysid: int = 255,
        compid: int = 190,
        key: bytes | None = None,
        host: str = "127.0.0.1",
    ) -> None:
        self.m = mavutil.mavlink_connection(
            f"udpout:{host}:{port}",
            source_system=sysid,
            source_component=compid,
            dialect="ardupilotmega",
        )
        self.mav = self.m.mav
        if key is not None:
            self.m.setup_signing(key, sign_outgoing=True)
        self.seen: collections.deque[Any] = collections.deque(maxlen=2000)
        self.asked: set[tuple[int, str]] = set()
        self.heartbeat()

    def close(self) -> None:
        self.m.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(
        self,
        kind: str | Sequence[str] | None = None,
        *,
        timeout: float = 3.0,
        cond: Callable[[Any], bool] | None = None,
        src: int | None = None,
        src_comp: int | None = None,
        ask: bool = True,
    ) -> Any:
        """Next message of ``kind`` (and matching ``cond``/source) within ``timeout`` s."""
        kinds = {kind} if isinstance(kind, str) else (set(kind) if kind is not None else None)
        if ask and src is not None and kinds:
            for k in sorted(kinds):
                self.ask(src, k)
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.5))
            if msg is None:
                continue
            self.seen.append(msg)
            if kinds is not None and msg.get_type() not in kinds:
                continue
            if src is not None and msg.get_srcSystem() != src:
                continue
            if src_comp is not None and msg.get_srcComponent() != src_comp:
                continue
            if cond is None or cond(msg):
                return msg

    def ask(self, target: int, kind: str, hz: float | None = None) -> None:
        """Ask ``target`` to stream ``kind`` on this link (once, unless ``hz`` is given)."""
        if hz is None and ((target, kind) in self.asked or kind not in ASKED_RATES):
            return
        rate = ASKED_RATES[kind] if hz is None else hz
        msgid = getattr(M, f"MAVLINK_MSG_ID_{kind}")
        interval = 1e6 / rate if rate > 0 else -1
        self.asked.add((target, kind))
        result = self.command(target, M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval)
        assert result == M.MAV_RESULT_ACCEPTED, f"{kind} refused ({result})"

    def wait_ready(self, target: int, timeout: float = 10.0) -> Any:
        """Wait until the EKF uses GPS (EKF_STATUS_REPORT: absolute horizontal position, no
        constant-position mode): what arming in GUIDED needs."""
        return self.recv(
            "EKF_STATUS_REPORT", src=target, timeout=timeout,
            cond=lambda e: e.flags & M.EKF_POS_HORIZ_ABS and not e.flags & M.EKF_CONST_POS_MODE,
        )  # fmt: skip

    def history(self, kind: str, src: int | None = None) -> list[Any]:
        """Messages of ``kind`` read so far (by any recv), oldest first."""
        return [
            m
            for m in self.seen
            if m.get_type() == kind and (src is None or m.get_srcSystem() == src)
        ]

    def drain(self, seconds: float = 0.05) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.m.recv_match(blocking=True, timeout=0.01)

    def command(
        self,
        target: int,
        cmd: int,
        *params: float,
        comp: int = 1,
        timeout: float = 1.0,
        retries: int = 3,
    ) -> int | None:
        """COMMAND_LONG with retries; the COMMAND_ACK result, or None if never acked."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            self.mav.command_long_send(target, comp, cmd, attempt, *p)
            ack = self.recv(
                "COMMAND_ACK", timeout=timeout, src=target, cond=lambda a: a.command == cmd
            )
            if ack is not None:
                return int(ack.result)
        return None

    def command_int(
        self,
        target: int,
        cmd: int,
        frame: int,
        params: Sequence[float],
        x: int,
        y: int,
        z: float,
        *,
        timeout: float = 1.0,
    ) -> int | None:
        p = list(params) + [0.0] * (4 - len(params))
        for _ in range(3):
            self.mav.command_int_send(target, 1, frame, cmd, 0, 0, *p, x, y, z)
            ack = self.recv(
                "COMMAND_ACK", timeout=timeout, src=target, cond=lambda a: a.command == cmd
            )
            if ack is not None:
                return int(ack.result)
        return None

    def set_mode(self, target: int, mode: int) -> int | None:
        return self.command(
            target, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode
        )

    def wait_mode(self, target: int, mode: int, timeout: float = 3.0) -> Any:
        return self.recv(
            "HEARTBEAT",
            src=target,
            src_comp=1,
            timeout=timeout,
            cond=lambda h: h.custom_mode == mode,
        )

    def wait_gps(self, target: int, timeout: float = 10.0) -> Any:
        return self.recv("GPS_RAW_INT", src=target, timeout=timeout, cond=lambda g: g.fix_type >= 3)

    def position(self, target: int, timeout: float = 3.0) -> Any:
        return self.recv("GLOBAL_POSITION_INT", src=target, timeout=timeout)


# ------------------------------------------------------------------------ mission client
def upload(
    gcs: Gcs,
    target: int,
    items: list[Any],
    mission_type: int = 0,
    *,
    timeout: float = 0.4,
    retries: int = 12,
) -> int | None:
    """Mission upload per the MAVLink spec, with timeouts and retries. Returns the ACK type."""
    mav = gcs.mav
    for it in items:
        it.target_system, it.target_component = target, 1
    mav.mission_count_send(target, 1, len(items), mission_type)
    last_sent = -1
    tries = 0
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        msg = gcs.recv(
            ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=timeout, src=target
        )
        if msg is None:
            tries += 1
            if tries > retries:
                return None
            if last_sent < 0:
                mav.mission_count_send(target, 1, len(items), mission_type)
            else:
                mav.send(items[last_sent])
            continue
        if msg.mission_type != mission_type:
            continue
        tries = 0
        if msg.get_type() == "MISSION_ACK":
            if msg.type == M.MAV_MISSION_INVALID_SEQUENCE:
                continue
            return int(msg.type)
        last_sent = msg.seq
        mav.send(items[msg.seq])
    return None


def download(
    gcs: Gcs, target: int, mission_type: int = 0, *, timeout: float = 0.4, retries: int = 12
) -> list[Any] | None:
    mav = gcs.mav
    count = None
    for _ in range(retries):
        mav.mission_request_list_send(target, 1, mission_type)
        msg = gcs.recv(
            "MISSION_COUNT",
            timeout=timeout,
            src=target,
            cond=lambda m: m.mission_type == mission_type,
        )
        if msg is not None:
            count = msg.count
            break
    if count is None:
        return None
    items: list[Any] = []
    for seq in range(count):
        for _ in range(retries):
            mav.mission_request_int_send(target, 1, seq, mission_type)
            msg = gcs.recv(
                "MISSION_ITEM_INT",
                timeout=timeout,
                src=target,
                cond=lambda m, seq=seq: m.seq == seq and m.mission_type == mission_type,
            )
            if msg is not None:
                items.append(msg)
                break
        else:
            return None
    mav.mission_ack_send(target, 1, M.MAV_MISSION_ACCEPTED, mission_type)
    return items


def item(
    seq: int,
    command: int,
    lat: float = 0.0,
    lon: float = 0.0,
    alt: float = 0.0,
    *,
    frame: int = 6,
    p1: float = 0.0,
    p2: float = 0.0,
    mission_type: int = 0,
) -> Any:
    return M.MAVLink_mission_item_int_message(
        1,
        1,
        seq,
        frame,
        command,
        0,
        1,
        p1,
        p2,
        0.0,
        0.0,
        round(lat * 1e7),
        round(lon * 1e7),
        alt,
        mission_type,
    )


# ------------------------------------------------------------------------- subprocess
class SitlProcess:
    def __init__(self, proc: subprocess.Popen[bytes], records: list[dict[str, Any]], log: Path):
        self.proc = proc
        self.records = records
        self.log = log

    def port(self, sysid: int, link: str = "gcs") -> int:
        rec = next(r for r in self.records if r["sysid"] == sysid)
        return int(rec[f"{link}_port"])

    @property
    def control_port(self) -> int:
        return int(self.records[0]["control_port"])

    def control(self, **request: Any) -> Any:
        return control(self.control_port, **request)


@contextmanager
def sitl_process(*args: str, vehicles: int, startup: float = 20.0) -> Iterator[SitlProcess]:
    """Run ``python -m sitl ARGS`` and read its per-vehicle JSON lines; SIGTERM at the end."""
    with tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False) as logf:
        log = Path(logf.name)
    stderr = log.open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=stderr,
    )
    try:
        records: list[dict[str, Any]] = []
        deadline = time.monotonic() + startup
        assert proc.stdout is not None
        fd = proc.stdout.fileno()
        buf = b""
        while len(records) < vehicles:
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                raise RuntimeError(f"sitl did not start: {log.read_text()[-2000:]}")
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                buf += os.read(fd, 1 << 20)
                *lines, buf = buf.split(b"\n")
                records.extend(json.loads(line) for line in lines if line.strip())
        yield SitlProcess(proc, records, log)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        stderr.close()


def control(port: int, *, timeout: float = 2.0, **request: Any) -> Any:
    """One JSON request on the control channel; raises AssertionError on an error reply."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.settimeout(timeout)
        request.setdefault("id", 1)
        sock.sendto(json.dumps(request).encode(), ("127.0.0.1", port))
        reply = json.loads(sock.recv(65536))
    finally:
        sock.close()
    if not reply["ok"]:
        raise AssertionError(reply["error"])
    return reply["result"]


def control_raw(port: int, payload: bytes, timeout: float = 2.0) -> dict[str, Any]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.settimeout(timeout)
        sock.sendto(payload, ("127.0.0.1", port))
        return dict(json.loads(sock.recv(65536)))
    finally:
        sock.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_base_port(vehicles: int, lo: int = 20000, hi: int = 29000) -> int:
    """A base port P such that P + 10*i and P + 10*i + 1 are all free right now."""
    import random

    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(lo, hi - 10 * vehicles) // 10 * 10
        socks = []
        try:
            for i in range(vehicles):
                for j in (0, 1):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + 10 * i + j))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range")
