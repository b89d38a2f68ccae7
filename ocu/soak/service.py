"""``ocu serve`` as a child process on 127.0.0.1, ended by PID (SIGTERM, or SIGKILL to test a
crash). Used by the soak harness and the tests."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from ocu.demo import DemoStack, die_with_parent

OCU = str(Path(sys.executable).parent / "ocu")


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class ServiceProcess:
    """One ``ocu serve`` process; ``start`` waits until its API answers."""

    def __init__(
        self,
        config: Path,
        db: Path,
        *,
        mavlink: list[str] | None = None,
        port: int | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.config, self.db = config, db
        self.env = env or {}  #: more environment (``OCU_*`` settings)
        self.port = port or free_tcp_port()
        self.mavlink = mavlink or [f"udpin:127.0.0.1:{free_udp_port()}"]
        self.proc: subprocess.Popen[bytes] | None = None
        self.log = db.with_suffix(".log")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def token(self) -> str:
        return self.db.with_name(self.db.name + ".token").read_text().strip()

    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def command(self) -> list[str]:
        """The ``ocu serve`` command line this process runs."""
        args = [OCU, "serve", "-c", str(self.config), "--db", str(self.db)]
        args += ["--port", str(self.port), "--log-level", "warning"]
        for m in self.mavlink:
            args += ["--mavlink", m]
        return args

    def start(self, timeout: float = 90.0) -> ServiceProcess:
        """Start it; wait up to ``timeout`` wall seconds for its API (20 s was not enough for
        a soak started beside an 8-hour one on two cores)."""
        args = self.command()
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                args,
                stdout=out,
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **self.env},
                preexec_fn=die_with_parent,  # a soak killed -9 leaves no OCU behind
            )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"ocu serve exited: {self.log.read_text()[-2000:]}")
            try:
                if httpx.get(self.url + "/api/health", timeout=0.5).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.kill()
        raise RuntimeError(f"ocu serve did not come up: {self.log.read_text()[-2000:]}")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def kill(self) -> None:
        """SIGKILL: the crash a restart must survive."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def service_for(stack: DemoStack, mission_file: Path, db: Path, **extra: object) -> ServiceProcess:
    """An ``ocu serve`` (not started) that flies ``stack``: ``mission_file`` plus the stack's
    ``[service]`` settings and ``extra`` ones, written beside the database."""
    config = stack.write_service_config(mission_file, db.with_name("mission.toml"), **extra)
    mavlink = stack.service_overrides()["mavlink"]
    assert isinstance(mavlink, list)
    return ServiceProcess(config, db, mavlink=[str(m) for m in mavlink])
