"""One drone's flight as a state machine: launch, its cycle leg by leg by rules 1-5, landing.

Policy only: no sockets. :class:`Flight` reads telemetry from an
:class:`~firmware_rules._autopilot.Autopilot`, commands it, and is advanced by :meth:`tick`.

- Every next waypoint comes from :func:`firmware_rules.next_step`; the energy decision at i^1
  from :mod:`firmware_rules._energy`.
- A leg is one straight line to one fixed target; arrival is the 3-D distance within
  SWARM_ACC_RAD. The target never changes mid-leg: a new table is adopted at the next leg
  boundary, and only return-now / land-now (emergencies) end a leg early.
- Takeoff climbs straight up to L; the way home is level at L to above the pad, then
  NAV_LAND (see :mod:`firmware_rules._procedures` for the procedures and altitudes).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._energy import EnergyLog, LegShape, another_round, estimate
from firmware_rules._geo import Position, distance_m, horizontal_m
from firmware_rules._procedures import ACCEPTED, MODE_TRIES, RETRY_S, Leg, Procedures
from firmware_rules._rules import Rule, cycle, next_step
from firmware_rules._state import AgentState
from firmware_rules._table import Table
from firmware_rules._waypoint import Waypoint

M = mavlink
S = AgentState
PROGRESS_M, PROGRESS_S = 0.5, 3.0


class Flight(Procedures):
    """The flight of one drone: :class:`Procedures` plus the policy of rules 1-5."""

    # ----------------------------------------------------------------------- commands
    def launch(self, now: float) -> tuple[int, str]:
        if self.state in (S.WAITING_GPS, S.ARMING, S.TAKING_OFF, S.FLYING):
            self.stop_pending = False
            return ACCEPTED, "already launched"
        if not self.state.on_ground:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, f"busy: {self.state.label}"
        if self.pending is not None:
            self.table, self.pending = self.pending, None
        layout = self.layout_from_params()
        problem = layout.problem()
        if problem is None and self.table is None:
            problem = "no waypoint table"
        if problem is None and self.table is not None:
            problem = layout.table_problem(self.table)
        battery_known = self.ap.t.battery_at is not None
        if problem is None and battery_known and not self._preflight():
            problem = f"battery too low to launch ({self.have():.0%} left)"
        if problem is not None:
            return M.MAV_RESULT_DENIED, problem
        self.layout = layout
        self.energy, self.estimate, self.rounds = EnergyLog(), None, 0
        self.stop_pending, self.reason, self.leg = False, "", None
        self._source, self._launched_at = None, now
        self._set(S.WAITING_GPS, now)
        return ACCEPTED, "launching"

    def stop(self, now: float) -> tuple[int, str]:
        if self.state in (S.WAITING_GPS, S.ARMING):
            self._cancel(now, "stopped before takeoff")
        elif self.state in (S.TAKING_OFF, S.FLYING):
            self.stop_pending = True
            self._emit("stop_pending")
        elif self.state is S.OVERRIDE:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, "the autopilot is not under agent control"
        return ACCEPTED, "stop"

    def return_now(self, now: float) -> tuple[int, str]:
        if self.state in (S.WAITING_GPS, S.ARMING):
            self._cancel(now, "return-now before takeoff")
            return ACCEPTED, "cancelled"
        if self.state is S.LANDING:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, "already landing"
        if self.state.on_ground or self.ap.t.position is None or self.layout is None:
            return M.MAV_RESULT_DENIED, "not flying"
        if self.state is S.OVERRIDE:
            self._want_guided = True
            self.ap.reset(M.MAV_CMD_DO_SET_MODE)
        here = self.ap.t.position
        target = self._pos(self.layout.pad_seq).at(self._cruise_alt())
        from_seq = self.leg.from_seq if self.leg else self.layout.pad_seq
        self._start(Leg("return_now", from_seq, self.layout.pad_seq, None, target, 0), now)
        self._emit("return_now", at=[here.lat, here.lon, here.alt])
        self._set(S.RETURNING, now)
        return ACCEPTED, "returning"

    def land_now(self, now: float) -> tuple[int, str]:
        if self.state in (S.WAITING_GPS, S.ARMING):
            self._cancel(now, "land-now before takeoff")
        elif (self.state.airborne or self.state is S.OVERRIDE) and not (
            self.state is S.LANDING and self.reason == "land_now"
        ):
            self._begin_landing(now, "land_now")
        return ACCEPTED, "landing"

    def offer_table(self, table: Table | None, now: float) -> None:
        """A newly accepted table: in force at once on the ground, else at the next leg."""
        if self.state.on_ground:
            self.table, self.pending = table, None
        else:
            self.pending = table
        self._emit("table", crc=table.crc if table else 0, pending=self.pending is not None)

    # --------------------------------------------------------------------------- tick
    def tick(self, now: float) -> None:
        ap, st = self.ap, self.state
        if st in (S.TAKING_OFF, S.FLYING, S.RETURNING) and ap.alive(now):
            px4_takeoff = st is S.TAKING_OFF and not ap.profile.guided_before_arm
            if not ap.t.armed and st is not S.TAKING_OFF:  # (on the pad: the launch aborts)
                self._override(now, "disarmed in flight")
                return
            if not ap.in_guided and not px4_takeoff and not self._want_guided:
                self._override(now, f"autopilot left the agent's mode (mode {ap.t.custom_mode})")
                return
        if st is S.WAITING_GPS:
            self._waiting(now)
        elif st is S.ARMING:
            self._arming(now)
        elif st is S.TAKING_OFF:
            self._taking_off(now)
        elif st in (S.FLYING, S.RETURNING):
            self._flying(now)
        elif st is S.LANDING:
            self._landing(now)
        elif st is S.OVERRIDE and ap.on_ground and ap.alive(now):
            self._set(S.LANDED, now)

    def _flying(self, now: float) -> None:
        ap, leg = self.ap, self.leg
        assert leg is not None
        if self._want_guided:
            if ap.in_guided:
                self._want_guided = False
            elif self._retry(M.MAV_CMD_DO_SET_MODE, MODE_TRIES, now, None):
                ap.set_mode(ap.profile.guided_mode, now)
            elif ap.attempts(M.MAV_CMD_DO_SET_MODE) >= MODE_TRIES:
                self._want_guided = False
                self._override(now, "GUIDED was not confirmed")
                return
        pos = ap.t.position
        dist = distance_m(pos, leg.target) if pos is not None else math.inf
        if dist <= self.params["SWARM_ACC_RAD"]:
            self._arrived(now)
            return
        self._keep_target(now, dist)

    def _keep_target(self, now: float, dist: float) -> None:
        """Make sure the autopilot holds this leg's target (the same one, never another)."""
        ap, leg = self.ap, self.leg
        assert leg is not None
        if ap.profile.setpoint_hz > 0:
            if now - self._sent_at >= 1.0 / ap.profile.setpoint_hz:
                self._send_target(now)
            return
        shown = ap.target_shown(leg.target, now)
        if shown is False and now - self._sent_at > RETRY_S:
            self._send_target(now)
        elif shown is None:
            if dist < self._mark[0] - PROGRESS_M:
                self._mark = (dist, now)
            elif now - self._mark[1] > PROGRESS_S and now - self._sent_at > PROGRESS_S:
                self._send_target(now)
                self._mark = (dist, now)

    def _send_target(self, now: float) -> None:
        assert self.leg is not None
        self.ap.goto(self.leg.target, now)
        self._sent_at = now

    def _arrived(self, now: float) -> None:
        leg, layout = self.leg, self.layout
        assert leg is not None and layout is not None
        self._emit("arrived", seq=leg.to_seq, kind=leg.kind)
        self._reached(leg.to_seq)
        if leg.kind in ("return", "return_now"):
            self._begin_landing(now, self.reason or leg.kind)
            return
        assert leg.to is not None
        go_on = True
        if leg.to == self._home:
            go_on = self._decide(leg, now)
        self._next(leg.to, now, another=go_on)

    def _decide(self, leg: Leg, now: float) -> bool:
        """Rules 3/5 at i^1: energy for another round (and no stop pending)?"""
        assert self.layout is not None and self._takeoff_from is not None
        if leg.kind == "cycle":
            self.rounds += 1
        used = self.metered()
        if used is not None:
            transit = horizontal_m(self._takeoff_from, leg.target)
            self.energy = self.energy.at_home(used, transit)
        self.estimate = estimate(
            self.energy, self.policy, round_legs=self._round_shapes(), back_legs=self._back_shapes()
        )
        have = self.have()
        go_on = not self.stop_pending and another_round(have, self.estimate)
        est = self.estimate
        self._emit(
            "decision", another_round=go_on, have=have, rounds=self.rounds,
            need=est.need if est else None, round=est.round if est else None,
            back=est.back if est else None, stop=self.stop_pending,
        )  # fmt: skip
        if not go_on:
            self.reason = "stop" if self.stop_pending else "energy"
        return go_on

    def _next(self, at: Waypoint, now: float, *, another: bool = True) -> None:
        """Start the leg rules 1-5 choose from waypoint ``at`` (a leg boundary)."""
        layout = self.layout
        assert layout is not None
        self._adopt_pending()
        step = next_step(
            drone_id=layout.drone_id, at=at, k=layout.k, n=layout.n, another_round=another
        )
        from_seq = layout.seq(at)
        if step.rule is Rule.RETURN:
            target = self._pos(layout.pad_seq).at(self._cruise_alt())
            self._start(
                Leg("return", from_seq, layout.pad_seq, step.to, target, int(step.rule)), now
            )
            self._set(S.RETURNING, now)
            return
        to_seq = layout.seq(step.to)
        kind = "launch" if step.rule is Rule.LAUNCH else "cycle"
        self._start(Leg(kind, from_seq, to_seq, step.to, self._pos(to_seq), int(step.rule)), now)
        if self.state is not S.FLYING:
            self._set(S.FLYING, now)

    def _start(self, leg: Leg, now: float) -> None:
        self.leg = leg
        self._mark = (math.inf, now)
        t = leg.target
        crc = self.table.crc if self.table else 0
        self._emit(
            "leg", kind=leg.kind, from_seq=leg.from_seq, to_seq=leg.to_seq, rule=leg.rule,
            target=[t.lat, t.lon, t.alt], table_crc=crc,
        )  # fmt: skip
        self._send_target(now)

    def _adopt_pending(self) -> None:
        table, layout = self.pending, self.layout
        if table is None or layout is None:
            return
        self.pending = None
        problem = layout.table_problem(table)
        if problem is not None:
            self._notify(M.MAV_SEVERITY_WARNING, f"new table not adopted: {problem}")
            return
        self.table = table
        self._emit("table_adopted", crc=table.crc)

    def _round_shapes(self) -> list[LegShape]:
        layout = self.layout
        assert layout is not None
        route = cycle(drone_id=layout.drone_id, k=layout.k, n=layout.n)
        pts = [self._pos(layout.seq(w)) for w in route]
        return [_shape(a, b) for a, b in zip(pts, pts[1:] + pts[:1], strict=True)]

    def _back_shapes(self) -> list[LegShape]:
        layout = self.layout
        assert layout is not None
        home = self._pos(layout.low_seq(layout.drone_id))
        pad = self._pos(layout.pad_seq)
        return [_shape(home, pad.at(home.alt)), LegShape(0.0, 0.0, max(home.alt - pad.alt, 0.0))]


def _shape(a: Position, b: Position) -> LegShape:
    dz = b.alt - a.alt
    return LegShape(horizontal_m(a, b), max(dz, 0.0), max(-dz, 0.0))
