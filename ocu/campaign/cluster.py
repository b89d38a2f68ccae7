"""A Ray cluster on this machine started as an operator would, with ``ray start``.

For the tests and the bench: ``ray start --head --block`` as a child process on 127.0.0.1 (its
GCS on ``port``, ``cpus`` worker slots, no dashboard, no usage statistics), ended by its PID
with SIGTERM, on which Ray drains and stops every process it started. The campaign then joins
it with ``ocu campaign --address 127.0.0.1:PORT``, as it would join any cluster.

Ray 2.x cannot run a second *node* on one machine without leaving the loopback (a worker node
needs a routable address and then listens on every interface), so the local cluster is one node
with ``cpus`` worker slots.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

RAY = str(Path(sys.executable).parent / "ray")
#: Ray's own switch that keeps a node on 127.0.0.1 (and binds nothing else)
LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}


class LocalCluster:
    """``ray start --head`` on ``127.0.0.1:port``; ``start`` returns once it blocks (is up)."""

    def __init__(self, port: int, cpus: int, log: Path) -> None:
        self.port, self.cpus, self.log = port, cpus, log
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def start(self, timeout: float = 120.0) -> LocalCluster:
        self.log.parent.mkdir(parents=True, exist_ok=True)
        with self.log.open("wb") as out:
            self.proc = subprocess.Popen(
                [RAY, "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
                 "--port", str(self.port), "--num-cpus", str(self.cpus),
                 "--include-dashboard", "false", "--disable-usage-stats"],
                stdout=out, stderr=subprocess.STDOUT, env={**os.environ, **LOOPBACK_ENV},
            )  # fmt: skip
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"ray start exited {self.proc.returncode}: see {self.log}")
            if b"block forever" in self.log.read_bytes():
                return self
            time.sleep(0.2)
        self.stop()
        raise RuntimeError(f"ray start did not come up in {timeout:.0f} s: see {self.log}")

    def stop(self, timeout: float = 60.0) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)  # Ray drains, then ends what it started
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def __enter__(self) -> LocalCluster:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
