"""``ocu demo`` as the operator runs it (a real process with its sitl and agent processes):
its MAVLink is signed unless told otherwise, and an unsigned one says so on the API."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.service.ocu_process import OCU, free_port, wait_for


def _demo(workdir: Path, *flags: str) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    proc = subprocess.Popen(
        [OCU, "demo", "--workdir", str(workdir), "--port", str(port), "--no-launch",
         "--spares", "0", "--duration", "120", *flags],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    return proc, f"http://127.0.0.1:{port}"


def _health(url: str) -> Any:
    try:
        r = httpx.get(url + "/api/health", timeout=2)
    except httpx.HTTPError:
        return None
    return r.json() if r.status_code == 200 and r.json()["airframes"] == 4 else None


def _end(proc: subprocess.Popen[bytes]) -> str:
    proc.send_signal(signal.SIGINT)  # Ctrl-C: the demo ends its children itself
    out, _ = proc.communicate(timeout=60)
    return out.decode(errors="replace")


@pytest.mark.parametrize("flags", [(), ("--no-signing",)], ids=["default", "no-signing"])
def test_the_demo_signs_its_mavlink_unless_told_not_to(tmp_path: Path, flags: tuple[str]) -> None:
    proc, url = _demo(tmp_path, *flags)
    try:
        health = wait_for("the demo's OCU and its 4 airframes", lambda: _health(url), 60)
    finally:
        out = _end(proc)
    key = tmp_path / "signing.key"
    if not flags:
        assert health["link"] == {"signed": True, "warning": None}, health
        assert stat.S_IMODE(key.stat().st_mode) == 0o600 and len(key.read_text().strip()) == 64
        assert "every link MAVLink 2 signed" in out, out
    else:
        assert health["link"]["signed"] is False and "unauthenticated" in health["link"]["warning"]
        assert not key.exists() and "unsigned (--no-signing)" in out, out


def _children(pid: int) -> set[int]:
    """The processes ``pid`` started (every thread's children, from /proc)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text()
        out |= {int(x) for x in text.split()}
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")[:120].decode()
    except OSError:
        return "(ended)"


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            continue
        if state != "Z":  # a zombie has ended; it waits only for its parent to reap it
            alive.add(p)
    return alive


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_nothing_outlives_the_demo(tmp_path: Path, sig: signal.Signals) -> None:
    """SIGTERM used to end only the demo itself: sitl and every agent kept running (only Ctrl-C
    was handled), and after kill -9 too. Now SIGTERM stops them in order, and on kill -9 the
    kernel ends them (PR_SET_PDEATHSIG)."""
    proc, url = _demo(tmp_path)
    children: set[int] = set()
    try:
        wait_for("the demo's OCU and its 4 airframes", lambda: _health(url), 60)
        children = _children(proc.pid)
        assert len(children) == 5, children  # sitl + one agent per drone
        proc.send_signal(sig)
        proc.communicate(timeout=60)
        # each child ends on its own SIGTERM (from the demo, or from the kernel on kill -9):
        # five shutdowns at once on a loaded two-core machine; say who is left if one hangs
        try:
            wait_for("every child of the demo to end", lambda: not _alive(children), 60)
        except AssertionError:
            left = {p: _cmdline(p) for p in _alive(children)}
            raise AssertionError(f"children outlived the demo: {left}") from None
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for pid in _alive(children):  # what a broken demo left: ours to end, by PID
            os.kill(pid, signal.SIGKILL)


def test_a_swarm_past_one_links_system_ids_is_refused_saying_how(tmp_path: Path) -> None:
    """1000 drones cannot share one link's 8-bit system ids: a clear refusal, nothing started
    (no sitl process nor work files left behind)."""
    config = Path(__file__).parents[2] / "configs" / "cells1000.toml"
    done = subprocess.run(
        [OCU, "demo", "-c", str(config), "--workdir", str(tmp_path / "w"), "--duration", "1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout + done.stderr
    assert "1001 airframes" in done.stderr and "at most 254" in done.stderr
    assert "id_offset" in done.stderr  # the way out: ocu serve over several links
    assert not (tmp_path / "w" / "sitl.json").exists()
