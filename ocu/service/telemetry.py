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

**Budgets.** A link with a budget (``?budget=B``, bytes per second of autopilot time: what its
radio carries) gets the rates :func:`ocu.link.budget.plan_rates` fits to it for the airframes
heard on it: every airframe on that link is asked for those rates, and asked again when the plan
changes them. The measured load (bytes in and out, :class:`ocu.link.load.LinkLoad`) is reported
per link; a link above :data:`SATURATED` of its budget, or whose airframes do not fit even at the
slowest rates, raises a ``link`` alarm (cleared below :data:`CLEARED`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.fleet.airframe import Airframe
from ocu.fleet.fleet import Fleet
from ocu.link.budget import RatePlan, Want, plan_rates
from ocu.link.endpoint import Endpoint
from ocu.link.hub import LinkHub
from ocu.service.events import EventLog

M = mavlink
ASK_EVERY_S = 3.0  #: wall seconds between the first two asks for one message of one airframe
ASK_MAX_S = 60.0  #: ... doubling up to this while the message still does not come
STALE_S = 3.0  #: a message not heard for this many wall seconds (or 3 intervals) is asked again
CHECK_S = 10.0  #: wall seconds between two checks that each stream comes at the rate asked
FAST_BY = 1.2  #: a stream this much faster than asked (+2) was not slowed: it is asked again
AGENT = M.MAV_COMP_ID_ONBOARD_COMPUTER
AGENT_REPORT = -1  #: the key of the agent's report among the streams' asks
SATURATED = 0.9  #: measured load (share of the budget) that raises the link alarm
CLEARED = 0.8  #: ... and below which it clears

#: what the OCU wants from every autopilot, and the slowest it accepts on a busy radio
#: (autopilot seconds). Positions: the live safety monitor needs 2 Hz at least (it widens its
#: separation check by how far a drone could have flown since its last position).
STATUS_WANTS: tuple[Want, ...] = (
    Want(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.25, 0.5),
    Want(M.MAVLINK_MSG_ID_SYS_STATUS, 0.5, 5.0),
    Want(M.MAVLINK_MSG_ID_GPS_RAW_INT, 0.5, 5.0),
    Want(M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.5, 5.0),
    Want(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0.5, 2.0),  # landed state: airborne or not
)
#: message id -> interval (s of autopilot time) on a link without a budget
STATUS_STREAMS: dict[int, float] = {w.msgid: w.interval_s for w in STATUS_WANTS}


class TelemetryRates:
    """Keeps every live airframe streaming ``streams`` to the OCU (call :meth:`tick` often).

    ``wants``: plan the rates of budgeted links (see the module docstring); ``extra``: streams
    another asker keeps at fixed intervals (the wind watch's), counted in the budget;
    ``agent_report_s``: how often each airframe's agent sends its report (None: no agents).
    A link's plan is made for the most airframes heard on it at once (a lost drone's spare
    takes its air time), so it changes only while the swarm grows.
    """

    def __init__(
        self, *, hub: LinkHub, fleet: Fleet, streams: Mapping[int, float],
        clock: Callable[[], float] = time.time, wants: Sequence[Want] = (),
        extra: Mapping[int, float] | None = None, time_scale: float = 1.0,
        events: EventLog | None = None, agent_report_s: float | None = 1.0,
    ) -> None:  # fmt: skip
        self.hub, self.fleet = hub, fleet
        self.streams = dict(streams)
        self.wants = tuple(wants)
        self.extra = dict(extra or {})
        self.time_scale = time_scale
        self._events = events
        self.agent_report_s = agent_report_s  #: the onboard agents' report interval (None: none)
        self._clock = clock
        #: (sysid, msgid) -> (when last asked, the wait before asking again)
        self._asked: dict[tuple[int, int], tuple[float, float]] = {}
        self._rate: dict[tuple[int, int], float] = {}  #: the interval last asked for
        self._sized: dict[Endpoint, int] = {}  #: airframes each link's plan is made for
        self._plans: dict[Endpoint, RatePlan] = {}
        self._alarmed: dict[Endpoint, str] = {}
        self._lock = threading.Lock()
        #: messages of every asked stream since the last check: an ask lost on a full radio
        #: leaves a stream at its old, faster rate, which only counting shows
        self._count: dict[tuple[int, int], int] = {}
        self._checked = clock()
        self._recheck: set[tuple[int, int]] = set()
        hub.add_listener(self._heard)

    def _heard(self, msg: Any, sysid: int) -> None:
        key = (sysid, msg.get_msgId())
        if key in self._rate:
            self._count[key] = self._count.get(key, 0) + 1

    def _check_rates(self, now: float) -> None:
        span = now - self._checked
        if span < CHECK_S:
            return
        self._checked = now
        counts, self._count = self._count, {}
        for key, interval in list(self._rate.items()):
            expected = span * self.time_scale / interval
            if counts.get(key, 0) > FAST_BY * expected + 2:
                self._recheck.add(key)

    def tick(self) -> int:
        """Ask for every stale stream and every changed rate; judge the links' load. Returns
        how many requests were sent."""
        now = self._clock()
        self._check_rates(now)
        groups: dict[Endpoint | None, list[Airframe]] = {}
        for af in list(self.fleet.airframes.values()):
            if not af.lost:
                groups.setdefault(self.hub.link_of(af.sysid), []).append(af)
        sent = 0
        for ep, afs in groups.items():
            intervals = self.streams
            plan = self._plan(ep, len(afs))
            if plan is not None:
                intervals = plan.intervals
            for af in afs:
                sent += self._keep(af, intervals, now, budgeted=plan is not None)
                if self.wants:
                    sent += self._know_agent(af, now)
        self._judge()
        return sent

    def _plan(self, ep: Endpoint | None, heard: int) -> RatePlan | None:
        budget = self.hub.budgets.get(ep) if ep is not None else None
        if ep is None or budget is None or not self.wants:
            return None
        size = max(self._sized.get(ep, 0), heard)
        plan = self._plans.get(ep)
        if plan is None or size != self._sized.get(ep):
            self._sized[ep] = size  # (never smaller: a lost drone's spare takes its air time)
            plan = plan_rates(
                self.wants, budget_bps=budget, airframes=size, signed=ep.signed,
                extra=self.extra, agent_report_s=self.agent_report_s,
            )  # fmt: skip
            with self._lock:
                self._plans[ep] = plan
        return plan

    def _keep(
        self, af: Airframe, intervals: Mapping[int, float], now: float, *, budgeted: bool
    ) -> int:
        sent = 0
        for msgid, interval in intervals.items():
            key = (af.sysid, msgid)
            heard = af.seen.get(msgid)
            stale_after = max(STALE_S, 3.0 * interval / self.time_scale)
            asked_for = self._rate.get(key)
            changed = key in self._recheck or (
                asked_for is not None and abs(asked_for - interval) > 0.05 * interval
            )
            fresh = heard is not None and now - heard < stale_after
            if fresh and not changed and (asked_for is not None or not budgeted):
                self._asked.pop(key, None)  # it comes: ask at once when it stops
                continue
            if not fresh:
                asked, wait = self._asked.get(key, (-math.inf, ASK_EVERY_S / 2))
                if now - asked < wait:
                    continue
                self._asked[key] = (now, min(2.0 * wait, ASK_MAX_S))
            self._rate[key] = interval
            self._recheck.discard(key)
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

    def _know_agent(self, af: Airframe, now: float) -> int:
        """An agent sends its report's values when they change (and all every 10 s): one heard
        whose report this OCU has not heard yet (it restarted, or just met the agent) is asked
        for the whole report, with the streams' backoff."""
        if af.agent.last_seen <= 0.0 or af.agent.identified > 0.0:
            self._asked.pop((af.sysid, AGENT_REPORT), None)
            return 0
        key = (af.sysid, AGENT_REPORT)
        asked, wait = self._asked.get(key, (-math.inf, ASK_EVERY_S / 2))
        if now - asked < wait:
            return 0
        self._asked[key] = (now, min(2.0 * wait, ASK_MAX_S))
        self.hub.send(
            self.hub.encode(
                "command_long", af.sysid, AGENT, M.MAV_CMD_REQUEST_MESSAGE, 0,
                0.0, 0, 0, 0, 0, 0, 0,
            ),
            af.sysid,
        )  # fmt: skip
        return 1

    # -- load --------------------------------------------------------------------------------
    def _judge(self) -> None:
        for ep, budget in self.hub.budgets.items():
            if budget is None:
                continue
            bps = self.hub.loads[ep].rate() / self.time_scale
            load = bps / budget
            plan = self._plans.get(ep)
            unfit = plan is not None and not plan.fits
            alarmed = ep in self._alarmed
            if not alarmed and (load >= SATURATED or unfit):
                why = (
                    f"{plan.airframes} airframes need {plan.planned_bps:.0f} B/s at the slowest "
                    f"rates the safety monitor accepts; it carries at most {plan.max_airframes}"
                    if unfit and plan is not None
                    else f"{load:.0%} of its {budget:.0f} B/s carried ({bps:.0f} B/s)"
                )
                text = (
                    f"MAVLink link {ep.url} is saturated: {why}. Positions may come late or "
                    "be lost: fly fewer drones behind this radio, or add one"
                )
                self._alarmed[ep] = text
                if self._events is not None:
                    self._events.emit(
                        "alarm", "link", text,
                        data={"link": ep.url, "load": load, "budget_bps": budget,
                              "measured_bps": bps, "fits": not unfit},
                    )  # fmt: skip
            elif alarmed and load < CLEARED and not unfit:
                del self._alarmed[ep]
                if self._events is not None:
                    self._events.emit(
                        "info", "link",
                        f"MAVLink link {ep.url} back within its budget: {load:.0%} of "
                        f"{budget:.0f} B/s",
                        data={"link": ep.url, "load": load, "budget_bps": budget,
                              "measured_bps": bps, "fits": True},
                    )  # fmt: skip

    # -- figures -----------------------------------------------------------------------------
    def json(self) -> dict[str, float]:
        """The rates asked for on links without a budget, by message name (Hz of autopilot
        time)."""
        return {M.mavlink_map[m].msgname: round(1.0 / iv, 3) for m, iv in self.streams.items()}

    def links(self) -> list[dict[str, Any]]:
        """Per link: its budget, measured load (bytes/s of autopilot time, in and out), the
        planned rates, and whether it is saturated."""
        out = []
        with self._lock:
            plans = dict(self._plans)
        for ep, budget in self.hub.budgets.items():
            load = self.hub.loads[ep]
            bps = load.rate() / self.time_scale
            plan = plans.get(ep)
            out.append(
                {
                    "link": ep.url,
                    "budget_bps": budget,
                    "measured_bps": round(bps, 1),
                    "load": None if budget is None else round(bps / budget, 3),
                    "saturated": ep in self._alarmed,
                    "alarm": self._alarmed.get(ep),
                    "plan": None if plan is None else plan.json(),
                }
            )
        return out
