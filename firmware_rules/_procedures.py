"""The autopilot procedures of a flight, and the state they share with the flight policy.

Launch (wait for a 3-D fix and a position, GUIDED confirmed from HEARTBEAT, arm, NAV_TAKEOFF
straight up to L) and landing (NAV_LAND, LAND confirmed from HEARTBEAT, wait until disarmed on
the ground): each step is a command, confirmed by telemetry, re-sent every second up to a
number of tries. :class:`~firmware_rules._flight.Flight` adds the policy on top: the legs of
rules 1-5, the energy decision and the operator's commands.

Altitudes: table altitudes are metres above the maintenance site; the autopilot's home is
where it armed, its pad, at the pad's table altitude Z. Targets are sent as table altitude
minus Z (relative to the autopilot's home).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._autopilot import Autopilot
from firmware_rules._energy import (
    EnergyLog,
    EnergyPolicy,
    Estimate,
    Source,
    best_source,
    meter,
    preflight_ok,
    used_fraction,
)
from firmware_rules._geo import Position
from firmware_rules._params import Params
from firmware_rules._state import AgentState
from firmware_rules._table import Layout, Table
from firmware_rules._track import Track
from firmware_rules._waypoint import Level, Waypoint, maintenance

M = mavlink
S = AgentState
ACCEPTED = M.MAV_RESULT_ACCEPTED
RETRY_S = 1.0
MODE_TRIES, ARM_TRIES, TAKEOFF_TRIES, LAND_TRIES = 10, 15, 5, 10
ARMED_WAIT_S = 3.0  #: an accepted arm must show in HEARTBEAT within this, or is re-sent

Emit = Callable[..., None]
Notify = Callable[[int, str], None]


@dataclass(frozen=True, slots=True)
class Leg:
    """A straight leg: table seqs it joins, the fixed target, and why it is flown."""

    kind: str  #: takeoff, launch, cycle, return, return_now
    from_seq: int
    to_seq: int
    to: Waypoint | None
    target: Position  #: altitude relative to the autopilot's home
    rule: int  #: the paper's rule number (0: takeoff or an emergency leg)
    start: Position | None = None  #: the planned start (None: the takeoff, straight up)


class Procedures:
    """Shared flight state and the launch / landing procedures (see the module doc)."""

    def __init__(
        self, *, ap: Autopilot, params: Params, emit: Emit, notify: Notify,
        reached: Callable[[int], None],
    ) -> None:  # fmt: skip
        self.ap = ap
        self.params = params
        self._emit = emit
        self._notify = notify
        self._reached = reached
        self.state = S.IDLE
        self.leg: Leg | None = None
        self.layout: Layout | None = None
        self.table: Table | None = None  #: the table in force
        self.pending: Table | None = None  #: accepted, flown from the next leg boundary
        self.energy = EnergyLog()
        self.estimate: Estimate | None = None
        self.last_estimate: Estimate | None = None  #: of the previous flight
        self.rounds = 0
        self.flights = 0
        self.stop_pending = False
        self.reason = ""
        self._sub = ""
        self._want_guided = False
        self._land_confirmed = False
        self._braking = False  #: land-now: braking along the leg before NAV_LAND
        self._brake_until = math.inf  #: when braking gives up resting first (wall clock)
        self.track: Track | None = None  #: the reference on the leg flown (not the takeoff)
        self._clock_seen: float | None = None  #: autopilot clock of the last position used
        self._sent_clock = -math.inf  #: autopilot clock of the last setpoint sent
        self._end_clock: float | None = None  #: autopilot clock when the reference ended
        self._transit_clock: float | None = None  #: autopilot clock when the transit began
        self._takeoff_from: Position | None = None
        self._source: Source | None = None
        self._launched_at = -math.inf
        self._waiting_for: str | None = None  #: what a waiting launch last said it waits for

    # ------------------------------------------------------------------------ derived
    @property
    def policy(self) -> EnergyPolicy:
        p = self.params
        return EnergyPolicy(p["SWARM_RESERVE"], p["SWARM_RND_MARG"], p["SWARM_RTN_FAC"])

    def layout_from_params(self) -> Layout:
        p = self.params
        return Layout(
            drone_id=p.whole("SWARM_ID"), k=p.whole("SWARM_K"), n=p.whole("SWARM_N"),
            vbase=p.whole("SWARM_VBASE"), vtotal=p.whole("SWARM_VTOTAL"),
            dbase=p.whole("SWARM_DBASE"),
        )  # fmt: skip

    def _capacities(self) -> tuple[float | None, float | None]:
        p = self.params
        return p["SWARM_BATT_MAH"] or self.ap.t.capacity_mah, p["SWARM_BATT_WH"] or None

    def used(self) -> float | None:
        """The pessimistic used fraction (what the decision takes as battery left)."""
        mah, wh = self._capacities()
        return used_fraction(self.ap.t.battery, capacity_mah=mah, capacity_wh=wh)

    def metered(self) -> float | None:
        """The used fraction on this flight's cost source (see :mod:`firmware_rules._energy`)."""
        if self._source is None:
            return None
        mah, wh = self._capacities()
        got = meter(self.ap.t.battery, self._source, capacity_mah=mah, capacity_wh=wh)
        return None if got is None else got[0]

    def have(self) -> float | None:
        used = self.used()
        return None if used is None else 1.0 - used

    def _pos(self, seq: int) -> Position:
        """Table position of ``seq`` with its altitude relative to the autopilot's home."""
        assert self.table is not None and self.layout is not None
        pad_z = self.table.position(self.layout.pad_seq).alt
        p = self.table.position(seq)
        return p.at(p.alt - pad_z)

    @property
    def _home(self) -> Waypoint:
        assert self.layout is not None
        return Waypoint(self.layout.drone_id, Level.LOW)

    def _cruise_alt(self) -> float:
        assert self.layout is not None
        return self._pos(self.layout.low_seq(self.layout.drone_id)).alt

    def _preflight(self) -> bool:
        return preflight_ok(self.have(), self.policy, self.last_estimate)

    def _next(self, at: Waypoint, now: float, *, another: bool = True) -> None:
        """Start the leg rules 1-5 choose from ``at``: the flight policy's job."""
        raise NotImplementedError

    # ------------------------------------------------------------------------- launch
    def _waiting(self, now: float) -> None:
        ap = self.ap
        missing = ap.not_ready(since=self._launched_at)
        if missing is not None:
            cause = missing.split(" (", 1)[0]
            if self._waiting_for != cause:
                self._waiting_for = cause  # said once per cause, not every tick
                self._notify(M.MAV_SEVERITY_INFO, f"launch waits for {missing}")
            return
        fresh = ap.t.battery_at is not None and ap.t.battery_at > self._launched_at
        if not fresh:
            return  # a battery sample from before the launch may predate a battery swap
        if self._waiting_for is not None:
            self._waiting_for = None
            self._notify(M.MAV_SEVERITY_INFO, "autopilot ready: arming")
        if not self._preflight():
            self._abort(now, "battery too low to launch")
            return
        self._sub = "mode" if ap.profile.guided_before_arm else "arm"
        ap.reset(M.MAV_CMD_DO_SET_MODE)
        ap.reset(M.MAV_CMD_COMPONENT_ARM_DISARM)
        self._set(S.ARMING, now)

    def _arming(self, now: float) -> None:
        ap = self.ap
        if self._sub == "mode":
            if ap.in_guided:
                self._sub = "arm"
            elif self._retry(M.MAV_CMD_DO_SET_MODE, MODE_TRIES, now, "GUIDED was not confirmed"):
                ap.set_mode(ap.profile.guided_mode, now)
            return
        if ap.t.armed:
            assert ap.t.position is not None
            self._takeoff_from = ap.t.position
            ap.reset(M.MAV_CMD_NAV_TAKEOFF)
            mah, wh = self._capacities()
            self._source = best_source(ap.t.battery, capacity_mah=mah, capacity_wh=wh)
            got = None
            if self._source is not None:
                got = meter(ap.t.battery, self._source, capacity_mah=mah, capacity_wh=wh)
            if got is not None:
                self.energy = self.energy.took_off(*got)
            self.leg = Leg(
                "takeoff", self.layout_seq_pad, self.layout_seq_pad, None,
                ap.t.position.at(self._cruise_alt()), 0,
            )  # fmt: skip
            self._set(S.TAKING_OFF, now)
            self._taking_off(now)
            return
        if ap.profile.guided_before_arm and not ap.in_guided:
            self._sub = "mode"
            return
        arm = M.MAV_CMD_COMPONENT_ARM_DISARM
        if ap.ack(arm) == ACCEPTED and ap.since_sent(arm, now) < ARMED_WAIT_S:
            return  # wait for the HEARTBEAT to show it armed
        if self._retry(
            M.MAV_CMD_COMPONENT_ARM_DISARM, ARM_TRIES, now, "the autopilot refused to arm"
        ):
            ap.arm(now)

    @property
    def layout_seq_pad(self) -> int:
        assert self.layout is not None
        return self.layout.pad_seq

    def _taking_off(self, now: float) -> None:
        ap, leg = self.ap, self.leg
        assert leg is not None and self._takeoff_from is not None
        pos = ap.t.position
        if not ap.t.armed:
            self._abort(now, "disarmed before the takeoff")
            return
        if ap.ack(M.MAV_CMD_NAV_TAKEOFF) != ACCEPTED:
            if self._retry(M.MAV_CMD_NAV_TAKEOFF, TAKEOFF_TRIES, now, "takeoff refused"):
                ap.takeoff(leg.target.alt, now)
            return
        radius = self.params["SWARM_ACC_RAD"]
        if pos is None or pos.alt < leg.target.alt - min(1.0, radius):
            return
        used = self.metered()
        if used is not None:
            self.energy = self.energy.climb_done(used, pos.alt - self._takeoff_from.alt)
        self._emit("took_off", alt=pos.alt, source=self._source.value if self._source else None)
        self._transit_clock = self.ap.t.position_clock
        self._want_guided = not ap.in_guided
        self._next(maintenance(self._n), now)

    @property
    def _n(self) -> int:
        assert self.layout is not None
        return self.layout.n

    # ------------------------------------------------------------------------ landing
    def _begin_landing(self, now: float, reason: str) -> None:
        self.reason = reason
        self._braking = False
        self._land_confirmed = False
        self._want_guided = False
        self.ap.reset(M.MAV_CMD_NAV_LAND)
        self.ap.reset(M.MAV_CMD_DO_SET_MODE)
        self.ap.land(now)
        self._set(S.LANDING, now)

    def _landing(self, now: float) -> None:
        ap = self.ap
        if ap.on_ground and ap.alive(now):
            self._set(S.LANDED, now)
            return
        if ap.in_land:
            self._land_confirmed = True
            return
        if self._land_confirmed and ap.t.armed:
            self._override(now, "the autopilot left LAND")
        elif self._retry(M.MAV_CMD_NAV_LAND, LAND_TRIES, now, None):
            ap.land(now)
        elif self._retry(M.MAV_CMD_DO_SET_MODE, LAND_TRIES, now, None):
            ap.set_mode(ap.profile.land_mode, now)

    # -------------------------------------------------------------------------- state
    def _retry(self, cmd: int, tries: int, now: float, fail: str | None) -> bool:
        """True when ``cmd`` should be (re)sent now; aborts with ``fail`` once out of tries."""
        if self.ap.since_sent(cmd, now) < RETRY_S:
            return False
        if self.ap.attempts(cmd) >= tries:
            if fail is not None:
                self._abort(now, fail)
            return False
        return True

    def _set(self, state: AgentState, now: float, **why: Any) -> None:
        if state is self.state:
            return
        old, self.state = self.state, state
        if state is S.LANDED:
            self.flights += 1
            self.last_estimate = self.estimate or self.last_estimate
            self.leg = None
            have = self.have()
            left = f", {have:.0%} left" if have is not None else ""
            self._notify(M.MAV_SEVERITY_INFO, f"landed ({self.reason or 'autopilot'}){left}")
        self._emit("state", state=state.label, previous=old.label, reason=self.reason, **why)

    def _abort(self, now: float, reason: str) -> None:
        self.reason = reason
        self._notify(M.MAV_SEVERITY_ERROR, f"launch aborted: {reason}")
        if self.ap.t.armed and self.state in (S.WAITING_GPS, S.ARMING, S.TAKING_OFF):
            self.ap.arm(now, arm=False)  # still on the pad: an autopilot refuses this in the air
        self.leg = None
        self._set(S.ABORTED, now)

    def _cancel(self, now: float, reason: str) -> None:
        self.reason = reason
        if self.ap.t.armed:
            self.ap.arm(now, arm=False)
        self.leg = None
        self._set(S.LANDED if self.flights else S.IDLE, now)

    def _override(self, now: float, reason: str) -> None:
        self.reason = reason
        self._notify(M.MAV_SEVERITY_WARNING, f"hands off: {reason}")
        self._set(S.OVERRIDE, now)
