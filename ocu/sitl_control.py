"""Client of the stand-in swarm's JSON control channel (``sitl --control-port``, UDP loopback).

One JSON object per datagram each way (the commands are documented in ``sitl._control``). Used
by the maintenance site's recharger in ``ocu demo`` and by the soak harness; ``ocu`` does not
import ``sitl``, it only speaks this wire format.
"""

from __future__ import annotations

import json
import socket
from typing import Any

from ocu.errors import OcuError


class SitlControl:
    """Requests to one ``sitl`` process's control port."""

    def __init__(self, addr: tuple[str, int], *, timeout: float = 2.0, tries: int = 3) -> None:
        self.addr = addr
        self.timeout = timeout
        self.tries = tries

    def call(self, **cmd: Any) -> Any:
        """The result of one command; an :class:`OcuError` that says why if it is refused or
        sitl does not answer (each try waits ``timeout`` seconds)."""
        for attempt in range(self.tries):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.settimeout(self.timeout)
                s.sendto(json.dumps({"id": attempt, **cmd}).encode(), self.addr)
                try:
                    reply = json.loads(s.recv(1 << 20))
                except (TimeoutError, ValueError):
                    continue
            if not isinstance(reply, dict) or not reply.get("ok"):
                error = reply.get("error") if isinstance(reply, dict) else reply
                raise OcuError(f"sitl refused {cmd}: {error}")
            return reply.get("result")
        raise OcuError(
            f"sitl at {self.addr[0]}:{self.addr[1]} did not answer {cmd}: is it running?"
        )

    def sim_time(self) -> float:
        """Simulated seconds since the swarm started."""
        return float(self.call(cmd="ping")["sim_time"])

    def state(self, sysid: int) -> dict[str, Any]:
        """A vehicle's true state (position, airborne, alive, battery...)."""
        return dict(self.call(cmd="state", sysid=sysid))
