"""Telemetry the OCU asks for: every autopilot streams only what a ground station requests.

ArduCopter's ``SRn_*`` stream rates default to 0, so a real autopilot sends nothing but its
HEARTBEAT until a client asks (the stand-in does the same). The OCU asks every airframe it hears
for the messages it needs — positions for the map and the live safety monitor, GPS, battery,
landed state — with SET_MESSAGE_INTERVAL on its own link (ArduPilot keeps intervals per link,
so the onboard agent's requests on its link do not serve the OCU). It asks again whenever a
message goes stale (an autopilot reboot forgets every interval): after ``ASK_EVERY_S``, then
backing off (doubling, up to ``ASK_MAX_S``) while it still does not come — an autopilot without
a battery monitor never sends BATTERY_STATUS, and a radio shared by a swarm should not carry
the same request every few seconds. Intervals are in the autopilot's time (simulated seconds
on a sped-up simulator).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.fleet.fleet import Fleet
from ocu.link.hub import LinkHub

M = mavlink
ASK_EVERY_S = 3.0  #: wall seconds between the first two asks for one message of one airframe
ASK_MAX_S = 60.0  #: ... doubling up to this while the message still does not come
STALE_S = 3.0  #: a message not heard for this many wall seconds is asked for again

#: what the OCU needs from every autopilot: message id -> interval (s of autopilot time)
STATUS_STREAMS: dict[int, float] = {
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,  # the safety monitor's positions, 4 Hz
    M.MAVLINK_MSG_ID_SYS_STATUS: 0.5,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,  # landed state: airborne or not
}


class TelemetryRates:
    """Keeps every live airframe streaming ``streams`` to the OCU (call :meth:`tick` often)."""

    def __init__(
        self, *, hub: LinkHub, fleet: Fleet, streams: Mapping[int, float],
        clock: Callable[[], float] = time.time,
    ) -> None:  # fmt: skip
        self.hub, self.fleet = hub, fleet
        self.streams = dict(streams)
        self._clock = clock
        #: (sysid, msgid) -> (when last asked, the wait before asking again)
        self._asked: dict[tuple[int, int], tuple[float, float]] = {}

    def tick(self) -> int:
        """Ask for every stale stream; returns how many requests were sent."""
        now = self._clock()
        sent = 0
        for af in list(self.fleet.airframes.values()):
            if af.lost:
                continue
            for msgid, interval in self.streams.items():
                key = (af.sysid, msgid)
                heard = af.seen.get(msgid)
                if heard is not None and now - heard < STALE_S:
                    self._asked.pop(key, None)  # it comes: ask at once when it stops
                    continue
                asked, wait = self._asked.get(key, (-math.inf, ASK_EVERY_S / 2))
                if now - asked < wait:
                    continue
                self._asked[key] = (now, min(2.0 * wait, ASK_MAX_S))
                self.hub.send(
                    self.hub.encode(
                        "command_long", af.sysid, M.MAV_COMP_ID_AUTOPILOT1,
                        M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                        float(msgid), float(round(interval * 1e6)), 0, 0, 0, 0, 0,
                    ),
                    af.sysid,
                )  # fmt: skip
                sent += 1
        return sent

    def json(self) -> dict[str, float]:
        """The rates asked for, by message name (Hz of autopilot time)."""
        return {M.mavlink_map[m].msgname: round(1.0 / iv, 3) for m, iv in self.streams.items()}
