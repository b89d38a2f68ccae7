"""Command-line behaviour: clear errors without tracebacks, the P+10*i port layout."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from sitl_helpers import HOME, REPO, Gcs, free_base_port, sitl_process


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sitl", *args], cwd=REPO, capture_output=True, text=True, timeout=30
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--vehicles", "2"], "--home"),
        (["--home", HOME], "--vehicles"),
        (["--vehicles", "0", "--home", HOME], "at least 1"),
        (["--vehicles", "2", "--home", "north"], "home"),
        (["--vehicles", "2", "--home", HOME, "--speedup", "-3"], "speedup"),
        (["--vehicles", "2", "--home", HOME, "--config", "/nonexistent.toml"], "cannot read"),
        (["--vehicles", "2", "--home", HOME, "--out", "nowhere"], "HOST:PORT"),
        (["--vehicles", "7000", "--home", HOME], "vehicles"),
    ],
)
def test_bad_input_is_a_clear_error(args: list[str], message: str) -> None:
    res = _run(*args)
    assert res.returncode == 2
    assert message in res.stderr
    assert "Traceback" not in res.stderr


def test_port_in_use_is_a_clear_error() -> None:
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 0))
    try:
        port = blocker.getsockname()[1]
        res = _run("--vehicles", "1", "--home", HOME, "--base-port", str(port))
        assert res.returncode == 2 and "cannot bind" in res.stderr and str(port) in res.stderr
        assert "Traceback" not in res.stderr
    finally:
        blocker.close()


def test_port_layout_out_and_config(tmp_path: Path) -> None:
    base = free_base_port(3)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(3)
    out_port = listener.getsockname()[1]
    cfg = tmp_path / "pads.json"
    pads = [[47.0 + i * 1e-4, 8.0, 400.0 + i] for i in range(3)]
    cfg.write_text(json.dumps({"vehicle": [{"home": p} for p in pads]}))
    args = [
        "--vehicles",
        "3",
        "--base-port",
        str(base),
        "--config",
        str(cfg),
        "--speedup",
        "5",
        "--out",
        f"127.0.0.1:{out_port}",
    ]
    try:
        with sitl_process(*args, vehicles=3) as p:
            for i, rec in enumerate(p.records):
                assert rec["gcs_port"] == base + 10 * i
                assert rec["companion_port"] == base + 10 * i + 1
                assert [rec["home"]["lat"], rec["home"]["lon"], rec["home"]["alt"]] == pads[i]
            # --out: every GCS link streams to the listening station without being asked
            senders = set()
            for _ in range(100):
                _, addr = listener.recvfrom(4096)
                senders.add(addr[1])
                if len(senders) == 3:
                    break
            assert senders == {base, base + 10, base + 20}
            gcs = Gcs(base + 20)
            pos = gcs.recv("GLOBAL_POSITION_INT", src=3, timeout=5, cond=lambda m: m.lat != 0)
            assert pos is not None and pos.alt == 402_000
            gcs.close()
        assert p.proc.returncode == 0
    finally:
        listener.close()


_REENTRANT_STOP = """
import signal, time
from sitl import Swarm
core = Swarm(vehicles=1, home=(47.0, 8.0, 400.0), base_port=0).open()
signal.signal(signal.SIGALRM, lambda *_: core.request_stop())
signal.setitimer(signal.ITIMER_REAL, 2e-4, 2e-4)  # a stop signal every 0.2 ms
end = time.monotonic() + 1.0
while time.monotonic() < end:  # ... arriving inside request_stop itself, again and again
    core.request_stop()
signal.setitimer(signal.ITIMER_REAL, 0)
core.close()
print("ok")
"""


def test_a_stop_signal_inside_a_stop_cannot_deadlock_sitl() -> None:
    """Ctrl-C reaches every process of the terminal's group and a parent's death signal can come
    on top: sitl's handler (request_stop) once took an Event's lock, and a second signal that
    arrived inside the first handler waited on that lock forever (``ocu demo`` killed with -9
    left sitl running). Here stop signals keep interrupting request_stop itself."""
    try:
        res = subprocess.run(
            [sys.executable, "-c", _REENTRANT_STOP], cwd=REPO, capture_output=True, text=True,
            timeout=60,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail("request_stop deadlocked when a signal arrived inside it")
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]
