"""A link's telemetry budget: the stream rates that fit a radio, and what they cost.

A telemetry radio carries a few kB/s (a 57.6 kbit/s SiK radio about 7 kB/s, both directions
together), and every drone behind it sends its autopilot's HEARTBEAT, its agent's report and
the streams the OCU asks for. Given a link's budget (bytes per second of autopilot time) and how
many airframes share it, :func:`plan_rates` picks one interval per stream:

- every stream has the interval the OCU wants and the longest it accepts (:class:`Want`); the
  position stream's longest is what the separation check needs (2 Hz: between two positions a
  drone at 10 m/s moves 5 m, which the live monitor adds to its check);
- the fixed load (heartbeats, the agent's report, the OCU's own heartbeat to each airframe)
  comes first; the streams share what is left of ``margin`` x budget: all at their wanted
  rates when that fits, else every rate the same fraction of the way from its slowest to its
  wanted (one factor for all, so no stream starves);
- when even the slowest rates do not fit, the plan says so (``fits`` False) with the most
  airframes the link could carry: the caller alarms, and asks for the slowest rates anyway.

Sizes are the largest each message can be on the wire (MAVLink 2 header and CRC, 13 more bytes
when signed; MAVLink 2 trims trailing zeros, so real frames are often a little shorter).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules import REPORT_FLOAT_EVERY_S as FLOAT_EVERY_S
from firmware_rules import REPORT_REFRESH_S as REFRESH_S

M = mavlink
HEADER_BYTES = 12  #: MAVLink 2: 10 bytes of header, 2 of CRC
SIGNATURE_BYTES = 13
MARGIN = 0.7  #: share of the budget the planned downlink may take: the rest is for commands,
#: pushes, and what the estimate misses (the alarm is on the measured load: see LinkLoad)


def wire_bytes(msgid: int, *, signed: bool = False) -> int:
    """The largest frame of message ``msgid`` on the wire."""
    payload: int = M.mavlink_map[msgid].unpacker.size
    return HEADER_BYTES + payload + (SIGNATURE_BYTES if signed else 0)


@dataclass(frozen=True, slots=True)
class Want:
    """One stream the OCU asks for: its wanted interval and the longest it accepts (seconds of
    autopilot time)."""

    msgid: int
    interval_s: float
    longest_s: float

    def __post_init__(self) -> None:
        if not 0 < self.interval_s <= self.longest_s:
            raise ValueError(f"stream {self.msgid}: need 0 < interval <= longest")


#: per airframe and second, what flows whatever the OCU asks: (message id, count per second)
FIXED_PER_AIRFRAME: tuple[tuple[int, float], ...] = (
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),  # the autopilot's
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),  # the OCU's, to it (uplink: the same air time)
    (M.MAVLINK_MSG_ID_TIMESYNC, 0.1),  # ArduPilot's own, every 10 s
)
#: the onboard agent's whole report (firmware_rules/_report.py): HEARTBEAT, MISSION_CURRENT,
#: 8 NAMED_VALUE_INT and 4 NAMED_VALUE_FLOAT
AGENT_REPORT: tuple[tuple[int, int], ...] = (
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 1),
    (M.MAVLINK_MSG_ID_NAMED_VALUE_INT, 8),
    (M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 4),
)
LEG_S = 10.0  #: a drone starts a new leg about this often (a leg of ~100 m at 8-10 m/s)
#: what a new leg changes in the report: MISSION_CURRENT, LEG_FROM, LEG_TO, LEG_RULE
LEG_CHANGE: tuple[tuple[int, int], ...] = (
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 1),
    (M.MAVLINK_MSG_ID_NAMED_VALUE_INT, 3),
)


def agent_report_bytes(*, signed: bool = False) -> int:
    """The agent's whole report, bytes."""
    return sum(n * wire_bytes(m, signed=signed) for m, n in AGENT_REPORT)


def agent_bps(report_s: float = 1.0, *, signed: bool = False) -> float:
    """What an agent in flight sends a second: its HEARTBEAT every ``report_s``, the whole
    report every ``REFRESH_S``, each new leg's values, and its 4 energy figures each
    ``FLOAT_EVERY_S`` (they move all the time)."""
    leg = sum(n * wire_bytes(m, signed=signed) for m, n in LEG_CHANGE)
    return (
        wire_bytes(M.MAVLINK_MSG_ID_HEARTBEAT, signed=signed) / report_s
        + agent_report_bytes(signed=signed) / REFRESH_S
        + leg / LEG_S
        + 4 * wire_bytes(M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, signed=signed) / FLOAT_EVERY_S
    )


def fixed_bps(*, signed: bool = False, agent_report_s: float | None = 1.0) -> float:
    """Bytes per second one airframe costs before any stream the OCU asks for (its agent
    reporting every ``agent_report_s``; None: no agent)."""
    base = sum(rate * wire_bytes(m, signed=signed) for m, rate in FIXED_PER_AIRFRAME)
    if agent_report_s is None:
        return base
    return base + agent_bps(agent_report_s, signed=signed)


@dataclass(frozen=True, slots=True)
class RatePlan:
    """What :func:`plan_rates` chose for every airframe of one link."""

    intervals: dict[int, float]  #: message id -> interval (s of autopilot time)
    airframes: int
    budget_bps: float
    planned_bps: float  #: the whole link's expected load at these rates
    fits: bool  #: the planned load is within margin x budget
    max_airframes: int  #: the most airframes the slowest rates fit in margin x budget
    factor: float  #: 1: every stream at its wanted rate; 0: at its slowest

    @property
    def load(self) -> float:
        return self.planned_bps / self.budget_bps if self.budget_bps > 0 else 0.0

    def json(self) -> dict[str, object]:
        return {
            "airframes": self.airframes,
            "budget_bps": self.budget_bps,
            "planned_bps": round(self.planned_bps, 1),
            "planned_load": round(self.load, 3),
            "fits": self.fits,
            "max_airframes": self.max_airframes,
            "rates_hz": {
                M.mavlink_map[m].msgname: round(1.0 / iv, 3) for m, iv in self.intervals.items()
            },
        }


def plan_rates(
    wants: Iterable[Want],
    *,
    budget_bps: float,
    airframes: int,
    signed: bool = False,
    margin: float = MARGIN,
    extra: Mapping[int, float] | None = None,
    agent_report_s: float | None = 1.0,
) -> RatePlan:
    """Intervals for ``wants`` so ``airframes`` fit ``margin`` x ``budget_bps`` (see the module
    docstring). ``extra``: other streams asked of every airframe at a fixed interval
    (message id -> s), counted as fixed load."""
    wants = list(wants)
    n = max(1, airframes)
    fixed = fixed_bps(signed=signed, agent_report_s=agent_report_s)
    fixed += sum(wire_bytes(m, signed=signed) / iv for m, iv in (extra or {}).items())
    size = {w.msgid: wire_bytes(w.msgid, signed=signed) for w in wants}
    slow = sum(size[w.msgid] / w.longest_s for w in wants)
    fast = sum(size[w.msgid] / w.interval_s for w in wants)
    room = margin * budget_bps / n - fixed  # bytes/s per airframe for the streams
    if fast <= room:
        factor = 1.0
    elif slow < room:
        factor = (room - slow) / (fast - slow)
    else:
        factor = 0.0
    intervals = {}
    for w in wants:  # rates, not intervals, move linearly: the cost is linear in the rate
        rate = 1.0 / w.longest_s + factor * (1.0 / w.interval_s - 1.0 / w.longest_s)
        intervals[w.msgid] = 1.0 / rate
    per = fixed + sum(size[m] / iv for m, iv in intervals.items())
    max_n = math.floor(margin * budget_bps / (fixed + slow)) if budget_bps > 0 else 0
    return RatePlan(
        intervals=intervals, airframes=n, budget_bps=budget_bps, planned_bps=per * n,
        fits=per * n <= margin * budget_bps * (1 + 1e-9), max_airframes=max_n, factor=factor,
    )  # fmt: skip
