"""``ocu demo``: a whole stand-in deployment on 127.0.0.1 — the ``sitl`` swarm (k drones plus
spares, each on its plan pad), one onboard agent process per vehicle, and the OCU service.

Processes are started here and ended here, by PID. Used by ``ocu demo`` and by the end-to-end
tests, so both run the same wiring. With a ``signing_key`` every link is MAVLink 2 signed: the
key goes (hex, mode 0600) to ``workdir/signing.key``, into every sitl vehicle, to every agent
(``--signing-key``) and to the OCU (``signing_key_file``).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ocu.config import MissionConfig
from ocu.errors import ConfigError
from ocu.planning.plan import build_plan
from ocu.ports import PortBlock, free_block, reserve_block

__all__ = ["DemoStack", "free_block", "free_udp_ports"]


def free_udp_ports(count: int) -> list[int]:
    socks, ports = [], []
    for _ in range(count):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(int(s.getsockname()[1]))
    for s in socks:
        s.close()
    return ports


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to a file only its owner can read (mode 0600, also if it existed)."""
    fd = os.open(path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
    os.fchmod(fd, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


MAX_VEHICLES = 254  #: one MAVLink link: system ids 1..254 (255 is the ground station)
_PR_SET_PDEATHSIG = 1
_prctl: Callable[..., int] | None
try:  # looked up before any fork: the child then only makes the one system call
    _prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux
    _prctl = None


def die_with_parent() -> None:
    """In a child between fork and exec: have the kernel send it SIGTERM when the process that
    started it dies, however it dies (kill -9 included), so no simulated vehicle or agent
    outlives its demo or soak. Linux only; elsewhere a clean exit still ends them (``stop``)."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class DemoStack:
    """The processes of a demo. ``start`` writes configs to ``workdir`` and launches them."""

    mission: MissionConfig
    workdir: Path
    spares: int = 1
    speedup: float = 5.0
    battery_wh: list[float] | None = None  #: per drone (spares get the first value)
    vehicle_overrides: dict[str, float] = field(default_factory=dict)
    #: per airframe (index g), sitl settings on top of ``vehicle_overrides`` (speeds, wind...)
    per_vehicle: list[dict[str, object]] = field(default_factory=list)
    sitl_args: list[str] = field(default_factory=list)  #: more ``python -m sitl`` flags
    signing_key: bytes | None = field(default=None, repr=False)  #: 32 bytes: sign every link
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    mavlink_port: int = 0
    control_port: int = 0
    base_port: int = 0
    #: the ports this stack holds while it runs (vehicles, then the OCU's and the control's)
    ports: PortBlock | None = field(default=None, repr=False)

    @property
    def vehicles(self) -> int:
        return build_plan(self.mission).drones + self.spares

    @property
    def signing_key_file(self) -> Path:
        return self.workdir / "signing.key"

    def sitl_config(self) -> dict[str, object]:
        plan = build_plan(self.mission)
        pads = plan.pads_geodetic()
        site = self.mission.site
        vehicles: list[dict[str, object]] = []
        for g in range(plan.drones + self.spares):
            if g < plan.drones:
                home = [float(pads[g, 0]), float(pads[g, 1]), 0.0]
            else:  # spares wait at the maintenance site, a few metres apart
                home = [site.lat + 4e-5 * (g - plan.drones + 1), site.lon, 0.0]
            v: dict[str, object] = {
                "sysid": g + 1,
                "home": home,
                "speed_h": self.mission.cruise_speed_mps,
                "speed_up": self.mission.climb_speed_mps,
                "speed_dn": self.mission.descent_speed_mps,
            }
            if self.battery_wh:
                v["battery_wh"] = self.battery_wh[min(g, len(self.battery_wh) - 1)]
            v.update(self.vehicle_overrides)
            if g < len(self.per_vehicle):
                v.update(self.per_vehicle[g])
            if self.signing_key is not None:
                v["signing_key"] = self.signing_key.hex()
            vehicles.append(v)
        return {"vehicle": vehicles}

    def start(self) -> DemoStack:
        """Launch sitl and the agents; on any failure (or a signal) end what was started."""
        try:
            return self._start()
        except BaseException:
            self.stop()
            raise

    def _start(self) -> DemoStack:
        if self.vehicles > MAX_VEHICLES:
            drones = self.vehicles - self.spares
            raise ConfigError(
                f"the demo flies {self.vehicles} airframes ({drones} drones + {self.spares} "
                f"spares) on one MAVLink link, whose system ids are 8-bit: at most "
                f"{MAX_VEHICLES}. Demo a plan of at most {MAX_VEHICLES - self.spares} drones, or "
                "fly a larger one with `ocu serve` over several links (--mavlink "
                "udpin:HOST:PORT?id_offset=1000 for the second, and so on)"
            )
        self.workdir.mkdir(parents=True, exist_ok=True)
        cfg = self.workdir / "sitl.json"
        signed: list[str] = []
        if self.signing_key is not None:
            if len(self.signing_key) != 32:
                raise ValueError(f"a signing key is 32 bytes, not {len(self.signing_key)}")
            _write_private(self.signing_key_file, self.signing_key.hex() + "\n")
            signed = ["--signing-key", str(self.signing_key_file)]
        _write_private(cfg, json.dumps(self.sitl_config(), indent=1))  # may hold the key
        # reserved, so a stack starting beside this one (a campaign's other soak) takes others
        self.ports = reserve_block(10 * self.vehicles + 2)
        self.base_port = self.ports.base
        self.mavlink_port = self.base_port + 10 * self.vehicles  # after the vehicles' ports
        self.control_port = self.mavlink_port + 1
        log = (self.workdir / "sitl.log").open("ab")
        self.procs["sitl"] = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sitl",
                "--config",
                str(cfg),
                "--base-port",
                str(self.base_port),
                "--speedup",
                str(self.speedup),
                "--out",
                f"127.0.0.1:{self.mavlink_port}",
                "--control-port",
                str(self.control_port),
                *self.sitl_args,
            ],
            stdout=subprocess.PIPE,
            stderr=log,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            preexec_fn=die_with_parent,
        )
        stdout = self.procs["sitl"].stdout
        assert stdout is not None
        for _ in range(self.vehicles):  # one JSON line per vehicle once its sockets are bound
            line = stdout.readline()
            if not line:
                raise RuntimeError(f"sitl did not start: see {self.workdir / 'sitl.log'}")
        for i in range(self.vehicles):
            alog = (self.workdir / f"agent_{i + 1}.log").open("ab")
            self.procs[f"agent{i + 1}"] = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "firmware_rules",
                    "--autopilot",
                    f"udpout:127.0.0.1:{self.base_port + 10 * i + 1}",
                    "--log",
                    str(self.workdir / f"agent_{i + 1}.flight.jsonl"),
                    *signed,
                ],
                stdout=alog,
                stderr=subprocess.STDOUT,
                preexec_fn=die_with_parent,
            )
        return self

    def service_overrides(self) -> dict[str, object]:
        """Settings for the OCU that flies this stack."""
        out: dict[str, object] = {
            "mavlink": [f"udpin:127.0.0.1:{self.mavlink_port}"],
            "recharger": f"sitl:127.0.0.1:{self.control_port}",
            "time_scale": self.speedup,
        }
        if self.signing_key is not None:
            out["signing_key_file"] = str(self.signing_key_file)
        return out

    def write_service_config(self, mission_file: Path, dest: Path, **extra: object) -> Path:
        """``mission_file`` plus a ``[service]`` table that flies this stack (and ``extra``
        settings, e.g. ``lost_after_s``): the file ``ocu serve -c`` takes."""
        text = mission_file.read_text(encoding="utf-8")
        try:
            has_service = "service" in tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{mission_file} is not valid TOML: {exc}") from None
        if has_service:
            raise ConfigError(
                f"{mission_file} has a [service] table of its own; the stand-in stack writes "
                "one: give a mission file without it"
            )
        values = {**self.service_overrides(), **extra}
        lines = [f"{k} = {json.dumps(v)}" for k, v in values.items()]
        dest.write_text(
            text + "\n[service]\n" + "\n".join(lines) + "\n",
            encoding="utf-8",
        )
        return dest

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.procs.clear()
        if self.ports is not None:
            self.ports.release()
            self.ports = None
