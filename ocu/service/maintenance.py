"""The maintenance site's recharger (Algorithm 1, step 8).

Real drones are recharged by people; the OCU only relaunches them once the battery reports
full again. The stand-in swarm (``sitl``) can be recharged through its control channel, so
``ocu demo`` and the tests close the loop without hands.
"""

from __future__ import annotations

from ocu.errors import OcuError


class Recharger:
    """Asks for an airframe to be recharged; the base does nothing (people do it: the event
    log tells them which airframe, and the OCU sees its battery fill)."""

    def recharge(self, sysid: int) -> bool:
        """Charge the airframe where it stands (on its pad); True once asked for."""
        return False

    def to_charger(self, sysid: int) -> bool:
        """Carry an airframe that gave its ID to a spare off its pad to a charger (it is a
        spare from then on); True once done."""
        return False

    def carry(self, *, tired: int, spare: int, lat: float, lon: float) -> bool:
        """Take airframe ``tired`` off a pad to a charger, then carry charged ``spare`` onto
        that pad (at ``lat``, ``lon``); True once done (people: the event log asks them)."""
        return False


class SitlRecharger(Recharger):
    """Recharges a ``sitl`` vehicle through its JSON control channel (UDP, loopback)."""

    def __init__(
        self, address: str, *, charge_s: float = 0.0, site: tuple[float, float] | None = None,
        drones: int = 0,
    ) -> None:  # fmt: skip
        host, _, port = address.rpartition(":")
        try:
            self._addr = (host or "127.0.0.1", int(port))
        except ValueError:
            raise OcuError(f"recharger {address!r} is not HOST:PORT") from None
        self.charge_s = charge_s  #: simulated seconds from empty to full
        self.site, self.drones = site, drones

    def _call(self, **cmd: object) -> bool:
        from ocu.sitl_control import SitlControl  # the stand-in's harness: loaded only for it

        try:
            SitlControl(self._addr, timeout=1.0, tries=1).call(**cmd)
        except OcuError:
            return False  # not disarmed on the ground yet, or sitl busy: asked again later
        return True

    def recharge(self, sysid: int) -> bool:
        return self._call(cmd="recharge", sysid=sysid, seconds=self.charge_s)

    def charger_at(self, sysid: int) -> tuple[float, float] | None:
        """The stand-in crew's charger for airframe ``sysid``: in the row of spares at the
        site, one place per airframe, a few metres apart (as ``ocu demo`` stands its spares)."""
        if self.site is None:
            return None
        return (self.site[0] + 4e-5 * (sysid - self.drones), self.site[1])

    def to_charger(self, sysid: int) -> bool:
        spot = self.charger_at(sysid)
        if spot is None:
            return False
        lat, lon = spot
        return self._call(cmd="place", sysid=sysid, lat=lat, lon=lon) and self.recharge(sysid)

    def carry(self, *, tired: int, spare: int, lat: float, lon: float) -> bool:
        return self.to_charger(tired) and self._call(cmd="place", sysid=spare, lat=lat, lon=lon)
