"""MAVLink routing between one vehicle's links, following ArduPilot's ``MAVLink_routing``.

Every message teaches the router that its sender ``(sysid, compid)`` is reachable on the link
it came in on. A message is processed locally when it is addressed to this vehicle (its system
and component, or a broadcast); it is forwarded, raw and unchanged, to every other link on
which a matching system/component has been seen; broadcasts go to every other link that has
seen anyone. A message for this system that goes to no other link (a component nobody has
heard from, or one heard only on the link it came in on) is processed locally too: so a
command for the companion (compid 191) is executed by the autopilot until the companion has
spoken, as on ArduCopter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

C = TypeVar("C")


@dataclass(frozen=True, slots=True)
class Decision(Generic[C]):
    """What to do with one incoming message."""

    local: bool
    forward: tuple[C, ...]


class Router(Generic[C]):
    """Routing table of one vehicle. ``C`` is the channel type (anything hashable)."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid = sysid
        self.compid = compid
        self._routes: dict[tuple[int, int], C] = {}

    def learn(self, src_sys: int, src_comp: int, channel: C) -> None:
        if src_sys == self.sysid and src_comp == self.compid:
            return  # our own echo
        if src_sys == 0:
            return
        self._routes[(src_sys, src_comp)] = channel

    def routes(self) -> dict[tuple[int, int], C]:
        return dict(self._routes)

    def decide(self, target_sys: int, target_comp: int, in_channel: C) -> Decision[C]:
        """``target_sys``/``target_comp`` are -1 when the message has no such field."""
        broadcast_sys = target_sys <= 0
        broadcast_comp = target_comp <= 0
        match_sys = broadcast_sys or target_sys == self.sysid
        local = match_sys and (broadcast_comp or target_comp == self.compid)
        if local and not broadcast_sys and not broadcast_comp:
            return Decision(True, ())
        out: list[C] = []
        for (sys_id, comp_id), ch in self._routes.items():
            if ch == in_channel or ch in out:
                continue
            if broadcast_sys or (
                target_sys == sys_id and (broadcast_comp or target_comp == comp_id or not match_sys)
            ):
                out.append(ch)
        return Decision(local or (match_sys and not out), tuple(out))
