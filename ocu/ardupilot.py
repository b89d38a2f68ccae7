"""Real ArduCopter SITL instances for tests and benchmarks: find the binary, start one instance
per drone on its plan pad, record the simulator's true positions.

The binary is ArduCopter 4.5.5 built for SITL (``../shared/ardupilot/``, see its README); its
path comes from ``ARDUPILOT_SITL`` (default ``../shared/ardupilot/arducopter`` beside the repo).
Instance ``i`` listens on TCP ``5760 + 10 i`` (SERIAL0: the OCU), ``+ 2`` (SERIAL1: the onboard
agent) and ``+ 3`` (SERIAL2: the recorder here), runs from a scratch folder of its own and
exits when its parent process does. The recorder asks SERIAL2 for ``SIM_STATE`` (the
simulator's own position, not the EKF's) and writes the rows ``sitl --record`` writes, so
:func:`ocu.soak.truth.load_truth` and every soak figure read it unchanged.
"""

from __future__ import annotations

import math
import os
import struct
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.errors import OcuError

M = mavlink
REPO = Path(__file__).resolve().parents[1]
DEFAULT_BINARY = REPO.parent / "shared" / "ardupilot" / "arducopter"
BASE_PORT = 5760
HOME_AMSL_M = 584.0  #: the pads' altitude above mean sea level in the simulator


def binary() -> Path | None:
    """The ArduCopter SITL binary (``ARDUPILOT_SITL`` or the default), or None if absent."""
    path = Path(os.environ.get("ARDUPILOT_SITL", str(DEFAULT_BINARY)))
    return path if path.is_file() and os.access(path, os.X_OK) else None


def port(instance: int, serial: int) -> int:
    """TCP port of SERIAL0/1/2 of an instance (SERIAL1 is +2, SERIAL2 +3)."""
    return BASE_PORT + 10 * instance + {0: 0, 1: 2, 2: 3}[serial]


def free_instances(count: int, *, start: int = 0, limit: int = 200) -> int:
    """The first instance index ``i >= start`` such that instances ``i .. i + count - 1`` have
    all their TCP ports free on 127.0.0.1 (two test runs or a bench beside a test then do not
    collide)."""
    import socket

    def free(idx: int) -> bool:
        for serial in (0, 1, 2):
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    s.bind(("127.0.0.1", port(idx, serial)))
                except OSError:
                    return False
        return True

    i = start
    while i < limit:
        bad = next((j for j in range(i, i + count) if not free(j)), None)
        if bad is None:
            return i
        i = bad + 1
    raise OcuError(f"no {count} free ArduCopter SITL instance slots below {limit}")


@dataclass
class Instance:
    index: int
    sysid: int
    home: tuple[float, float]
    proc: subprocess.Popen[bytes]
    workdir: Path

    def url(self, serial: int) -> str:
        return f"tcp:127.0.0.1:{port(self.index, serial)}"


def start_instances(
    homes: Sequence[tuple[float, float]],
    workdir: Path,
    *,
    speedup: float,
    params: dict[str, float] | None = None,
    first_instance: int = 0,
) -> list[Instance]:
    """One ArduCopter per home (lat, lon), sysid ``i + 1``, with extra ``params`` as defaults."""
    exe = binary()
    if exe is None:
        raise OcuError(
            f"no ArduCopter SITL binary at {os.environ.get('ARDUPILOT_SITL', DEFAULT_BINARY)} "
            "(set ARDUPILOT_SITL)"
        )
    defaults = exe.parent / "copter.parm"
    out: list[Instance] = []
    for i, (lat, lon) in enumerate(homes):
        idx = first_instance + i
        d = workdir / f"ardupilot_{idx}"
        d.mkdir(parents=True, exist_ok=True)
        for stale in ("eeprom.bin",):
            (d / stale).unlink(missing_ok=True)  # factory parameters plus the defaults files
        extra = d / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in (params or {}).items()), "utf-8")
        files = f"{defaults},{extra}" if defaults.exists() else str(extra)
        log = (d / "arducopter.log").open("wb")
        proc = subprocess.Popen(
            [
                str(exe), "--model", "+", "--speedup", f"{speedup:g}", "--defaults", files,
                f"-I{idx}", "--sysid", str(i + 1),
                "--home", f"{lat:.7f},{lon:.7f},{HOME_AMSL_M},0",
            ],
            cwd=d, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        log.close()
        out.append(Instance(idx, i + 1, (lat, lon), proc, d))
    return out


def stop_instances(instances: Sequence[Instance]) -> None:
    for inst in instances:
        if inst.proc.poll() is None:
            inst.proc.terminate()
    for inst in instances:
        try:
            inst.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            inst.proc.kill()
            inst.proc.wait()


class Recorder:
    """True positions of every instance from SIM_STATE on SERIAL2, as ``sitl --record`` rows
    (wall, sim, sysid, lat, lon, alt above the pad, airborne, alive) every ``every_s`` of
    simulated time; ``sim`` is the first instance's own clock (SYSTEM_TIME), which may run
    slower than ``speedup`` on a busy machine."""

    def __init__(
        self, instances: Sequence[Instance], path: Path, *, speedup: float, every_s: float = 0.2
    ) -> None:
        from pymavlink import mavutil

        self.instances = list(instances)
        self.path = path
        self.speedup = speedup
        self.every_s = every_s
        self._links: list[Any] = []
        for inst in self.instances:
            conn = mavutil.mavlink_connection(
                inst.url(2), source_system=250, source_component=190, autoreconnect=True
            )
            conn.mav = M.MAVLink(conn, srcSystem=250, srcComponent=190)  # MAVLink 2, in code
            self._links.append(conn)
        self.latest: dict[int, tuple[float, float, float]] = {}
        self.armed: dict[int, bool] = {}
        self.boot: dict[int, tuple[float, float]] = {}  #: sysid -> (its boot time s, wall)
        self.ekf_ready: set[int] = set()  #: sysids whose EKF uses GPS (arming allowed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ardupilot recorder", daemon=True)

    def start(self) -> Recorder:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for conn in self._links:
            conn.close()

    def _ask(self) -> None:
        for inst, conn in zip(self.instances, self._links, strict=True):
            for msgid, us in (
                (M.MAVLINK_MSG_ID_SIM_STATE, 50_000),
                (M.MAVLINK_MSG_ID_SYSTEM_TIME, 200_000),
            ):
                conn.mav.command_long_send(
                    inst.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, us, 0, 0, 0, 0, 0
                )

    def _run(self) -> None:
        asked = 0.0
        next_row = 0.0
        last_sim = 0.0
        t0 = time.time()
        with self.path.open("wb") as out:  # one run per file (load_truth refuses two)
            while not self._stop.is_set():
                now = time.time()
                if now - asked > 3.0:
                    self._ask()
                    asked = now
                for inst, conn in zip(self.instances, self._links, strict=True):
                    while (msg := conn.recv_match(blocking=False)) is not None:
                        self._take(inst.sysid, msg)
                first = self.instances[0].sysid
                if now >= next_row and len(self.latest) == len(self.instances):
                    boot, at = self.boot.get(first, (0.0, t0))
                    # the first autopilot's clock, between its reports at the asked speed-up
                    sim = max(boot + (now - at) * self.speedup, last_sim + 1e-6)
                    last_sim = sim
                    for inst in self.instances:
                        lat, lon, alt = self.latest[inst.sysid]
                        up = alt > 0.3 and self.armed.get(inst.sysid, False)
                        out.write(struct.pack("<8d", now, sim, inst.sysid, lat, lon, alt,
                                              float(up), 1.0))  # fmt: skip
                    out.flush()
                    next_row = now + self.every_s / self.speedup
                self._stop.wait(0.002)

    def _take(self, sysid: int, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "SIM_STATE" and msg.get_srcSystem() == sysid:
            lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7  # ArduPilot fills the int fields
            if (lat, lon) != (0.0, 0.0) and math.isfinite(msg.alt):
                self.latest[sysid] = (lat, lon, float(msg.alt) - HOME_AMSL_M)
        elif kind == "SYSTEM_TIME" and msg.get_srcComponent() == 1:
            self.boot[sysid] = (msg.time_boot_ms / 1000.0, time.time())
        elif kind == "STATUSTEXT" and "is using GPS" in str(msg.text):
            self.ekf_ready.add(sysid)  # "EKF3 IMU0 is using GPS": arming is allowed from now
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.armed[sysid] = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
