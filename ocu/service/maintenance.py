"""The maintenance site's recharger (Algorithm 1, step 8).

Real drones are recharged by people; the OCU only relaunches them once the battery reports
full again. The stand-in swarm (``sitl``) can be recharged through its control channel, so
``ocu demo`` and the tests close the loop without hands.
"""

from __future__ import annotations

from ocu.errors import OcuError


class Recharger:
    """Asks for an airframe to be recharged; the base does nothing (people do it)."""

    def recharge(self, sysid: int) -> bool:
        return False


class SitlRecharger(Recharger):
    """Recharges a ``sitl`` vehicle through its JSON control channel (UDP, loopback)."""

    def __init__(self, address: str) -> None:
        host, _, port = address.rpartition(":")
        try:
            self._addr = (host or "127.0.0.1", int(port))
        except ValueError:
            raise OcuError(f"recharger {address!r} is not HOST:PORT") from None

    def recharge(self, sysid: int) -> bool:
        from ocu.sitl_control import SitlControl  # the stand-in's harness: loaded only for it

        try:
            SitlControl(self._addr, timeout=1.0, tries=1).call(cmd="recharge", sysid=sysid)
        except OcuError:
            return False  # not disarmed on the ground yet, or sitl busy: asked again later
        return True
