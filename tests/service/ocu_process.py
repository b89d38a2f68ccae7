"""Run ``ocu serve`` as a real process on 127.0.0.1 for tests (the soak harness's runner)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from ocu.soak.service import OCU, free_udp_port
from ocu.soak.service import ServiceProcess as OcuProcess
from ocu.soak.service import free_tcp_port as free_port

__all__ = ["OCU", "OcuProcess", "free_port", "free_udp_port", "wait_for"]


def wait_for(what: str, check: Callable[[], Any], timeout: float, period: float = 0.2) -> Any:
    """Poll ``check`` until it returns something truthy (returned), or fail after ``timeout``."""
    deadline = time.monotonic() + timeout
    last: Any = None
    while time.monotonic() < deadline:
        last = check()
        if last:
            return last
        time.sleep(period)
    raise AssertionError(f"timed out waiting for {what}; last seen: {last!r}")
