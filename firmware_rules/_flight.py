"""One drone's flight as a state machine: launch, its cycle leg by leg by rules 1-5, landing.

Policy only: no sockets. :class:`Flight` reads telemetry from an
:class:`~firmware_rules._autopilot.Autopilot`, commands it, and is advanced by :meth:`tick`.

- Every next waypoint comes from :func:`firmware_rules.next_step`; the energy decision at i^1
  from :mod:`firmware_rules._energy`.
- A leg is the *planned* straight line from its planned start to one fixed end, flown by
  streaming the autopilot a reference that moves along it (:mod:`firmware_rules._track`), so
  the drone flies the segment the certificate assumed, not a line from wherever it happens to
  be. Arrival: the reference has reached the end and the drone is within SWARM_ACC_RAD of it
  (3-D), or it has waited ``SETTLE_S`` of autopilot time there (then it goes on and says how
  far off it was). The line never changes mid-leg: a new table is adopted at the next leg
  boundary, and only return-now / land-now (emergencies) end a leg early.
- Takeoff climbs straight up to L and the launch leg starts there, above where the drone took
  off (its pad, or where a spare stood); the way home is level at L to above the pad, then
  NAV_LAND (see :mod:`firmware_rules._procedures` for the procedures and altitudes).
"""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_rules._autopilot import SETPOINT_HZ
from firmware_rules._energy import EnergyLog, LegShape, another_round, estimate
from firmware_rules._geo import Position, distance_m, horizontal_m
from firmware_rules._procedures import ACCEPTED, MODE_TRIES, Leg, Procedures
from firmware_rules._rules import Rule, cycle, next_step
from firmware_rules._state import AgentState
from firmware_rules._table import Table
from firmware_rules._track import Limits, Track
from firmware_rules._waypoint import Waypoint

M = mavlink
S = AgentState
log = logging.getLogger("firmware_rules.flight")
#: autopilot seconds a drone may hold at a leg's end trying to come within SWARM_ACC_RAD
SETTLE_S = 5.0
#: land-now's braking ends by this many wall seconds after twice the reference's stopping
#: time, whatever happens to the position stream (NAV_LAND needs none)
BRAKE_SLACK_S = SETTLE_S + 5.0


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
        self._source, self._launched_at, self._waiting_for = None, now, None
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
        self._start(Leg("return_now", from_seq, self.layout.pad_seq, None, target, 0, here), now)
        self._emit("return_now", at=[here.lat, here.lon, here.alt])
        self._set(S.RETURNING, now)
        return ACCEPTED, "returning"

    def land_now(self, now: float) -> tuple[int, str]:
        """Land where it is: on a leg, first brake to rest *along* the leg (still in its
        corridor), then NAV_LAND straight down. ArduCopter's LAND from cruise brakes on its own
        stopping path: 2.3 m past the leg's line on ArduCopter SITL."""
        if self.state in (S.WAITING_GPS, S.ARMING):
            self._cancel(now, "land-now before takeoff")
        elif (self.state.airborne or self.state is S.OVERRIDE) and not (
            self.state is S.LANDING and self.reason == "land_now"
        ):
            track = self.track
            if self.state in (S.FLYING, S.RETURNING) and track is not None and not track.done:
                track.brake()
                self._end_clock = None
                self.reason, self._braking = "land_now", True
                self._brake_until = now + BRAKE_SLACK_S + 2.0 * track.duration_left()
                self._emit("braking", length=round(track.length, 2), s=round(track.s, 2))
                self._set(S.LANDING, now)
            else:
                self._land_here(now)
        return ACCEPTED, "landing"

    def _land_here(self, now: float) -> None:
        """NAV_LAND where the drone is. The way down is no planned leg: the agent reports it as
        one ending at table seq 0, so the OCU judges no corridor against the leg left behind."""
        here, leg = self.ap.t.position, self.leg
        if here is not None:
            from_seq = leg.from_seq if leg is not None else 0
            self.leg = Leg("land_now", from_seq, 0, None, here, 0, here)
            self._emit("leg", kind="land_now", from_seq=from_seq, to_seq=0, rule=0)
        self._begin_landing(now, "land_now")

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
        elif st is S.LANDING and self._braking:
            self._brake_to_rest(now)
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
        self._follow(now)
        if self._at_end():
            self._arrived(now)

    def _follow(self, now: float) -> None:
        """Advance the reference on the autopilot's clock, and stream it at SETPOINT_HZ."""
        track, t = self.track, self.ap.t
        assert track is not None
        clock = t.position_clock
        if clock is None or clock == self._clock_seen:
            return  # no new position: the autopilot flies on with the last reference's velocity
        self._clock_seen = clock
        was_done = track.done
        setpoint = track.advance(clock, t.position)
        rebooted = clock < self._sent_clock
        if rebooted or track.done != was_done or clock - self._sent_clock >= 1.0 / SETPOINT_HZ:
            self.ap.setpoint(setpoint, now)
            self._sent_clock = clock
            if log.isEnabledFor(logging.DEBUG):
                assert t.position is not None
                log.debug(
                    "setpoint t=%.2f s=%.2f/%.2f v=%.2f drone at %.2f, %.2f m off the line",
                    clock,
                    track.s,
                    track.length,
                    track.speed,
                    track.progress(t.position),
                    track.cross_track(t.position),
                )
        if track.done and self._end_clock is None:
            self._end_clock = clock

    def _brake_to_rest(self, now: float) -> None:
        """Land-now on a leg: follow the braking reference, then land where it rests."""
        track, t, ap = self.track, self.ap.t, self.ap
        assert track is not None
        if ap.alive(now) and not t.armed:
            self._braking = False
            self._override(now, "disarmed in flight")
            return
        if not ap.in_guided:
            self._braking = False
            if ap.in_land:  # LAND already (a failsafe, or the pilot): let it land
                self._begin_landing(now, "land_now")
            else:  # someone else flies it: hands off, as on any leg
                self._override(now, f"autopilot left the agent's mode (mode {t.custom_mode})")
            return
        self._follow(now)
        if now < self._brake_until:  # (no positions for long: land without resting first)
            if not track.done or t.position is None or self._end_clock is None:
                return
            assert t.position_clock is not None
            near = distance_m(t.position, track.end) <= self.params["SWARM_ACC_RAD"]
            if not near and t.position_clock - self._end_clock < SETTLE_S:
                return
        self._braking = False
        self._land_here(now)

    def _at_end(self) -> bool:
        """Arrived: the reference rests at the end and the drone is there (or has tried to be
        for SETTLE_S)."""
        track, t, leg = self.track, self.ap.t, self.leg
        assert track is not None and leg is not None
        if not track.done or t.position is None or self._end_clock is None:
            return False
        off = distance_m(t.position, leg.target)
        if off <= self.params["SWARM_ACC_RAD"]:
            return True
        assert t.position_clock is not None
        if t.position_clock - self._end_clock < SETTLE_S:
            return False
        self._emit("arrival_wide", seq=leg.to_seq, off_m=round(off, 2))
        return True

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
            clock, began = self.ap.t.position_clock, self._transit_clock
            seconds = clock - began if clock is not None and began is not None else 0.0
            self.energy = self.energy.at_home(used, transit, max(seconds, 0.0), self.used())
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
        self._adopt_pending(at)
        step = next_step(
            drone_id=layout.drone_id, at=at, k=layout.k, n=layout.n, another_round=another
        )
        from_seq = layout.seq(at)
        start = self._pos(from_seq)  # the planned start: the waypoint this leg leaves
        if step.rule is Rule.RETURN:
            target = self._pos(layout.pad_seq).at(self._cruise_alt())
            self._start(
                Leg("return", from_seq, layout.pad_seq, step.to, target, int(step.rule), start),
                now,
            )
            self._set(S.RETURNING, now)
            return
        to_seq = layout.seq(step.to)
        target = self._pos(to_seq)
        kind = "launch" if step.rule is Rule.LAUNCH else "cycle"
        if step.rule is Rule.LAUNCH:
            # above where it took off, at L: the takeoff's end. That is its pad, or where a
            # spare stood (the OCU measured that path, and its fence holds it): a line from the
            # pad instead would have it chase a reference hundreds of metres off, across its
            # fence
            start = (self._takeoff_from or start).at(target.alt)
        self._start(Leg(kind, from_seq, to_seq, step.to, target, int(step.rule), start), now)
        if self.state is not S.FLYING:
            self._set(S.FLYING, now)

    def _start(self, leg: Leg, now: float) -> None:
        self.leg = leg
        start = leg.start or self.ap.t.position or leg.target
        self.track = Track(start, leg.target, self.ap.limits())
        self._clock_seen, self._end_clock = None, None
        t = leg.target
        crc = self.table.crc if self.table else 0
        self._emit(
            "leg", kind=leg.kind, from_seq=leg.from_seq, to_seq=leg.to_seq, rule=leg.rule,
            start=[start.lat, start.lon, start.alt], target=[t.lat, t.lon, t.alt],
            table_crc=crc, cruise=round(self.track.cruise, 2),
        )  # fmt: skip
        self.ap.setpoint(self.track.setpoint(), now)
        self._sent_clock = self.ap.t.position_clock or -math.inf

    def _adopt_pending(self, at: Waypoint) -> None:
        """A pending table comes into force at this leg boundary (waypoint ``at``), unless it
        moves ``at`` itself: the next leg would then start where the drone is not, and it
        would hop from the old place to the new one on no leg of either table. It stays on the
        table it flies one more leg (the edit moves one vertex, never the next one too)."""
        table, layout = self.pending, self.layout
        if table is None or layout is None:
            return
        problem = layout.table_problem(table)
        if problem is not None:
            self.pending = None
            self._notify(M.MAV_SEVERITY_WARNING, f"new table not adopted: {problem}")
            return
        if self.table is not None:
            seq = layout.seq(at)
            moved = distance_m(self.table.position(seq), table.position(seq))
            if moved > self.params["SWARM_ACC_RAD"]:
                self._emit("table_deferred", seq=seq, moved_m=round(moved, 2))
                return
        self.pending = None
        self.table = table
        self._emit("table_adopted", crc=table.crc)

    def _round_shapes(self) -> list[LegShape]:
        layout = self.layout
        assert layout is not None
        route = cycle(drone_id=layout.drone_id, k=layout.k, n=layout.n)
        pts = [self._pos(layout.seq(w)) for w in route]
        limits = self.ap.limits()
        return [_shape(a, b, limits) for a, b in zip(pts, pts[1:] + pts[:1], strict=True)]

    def _back_shapes(self) -> list[LegShape]:
        layout = self.layout
        assert layout is not None
        home = self._pos(layout.low_seq(layout.drone_id))
        pad = self._pos(layout.pad_seq)
        back = _shape(home, pad.at(home.alt), self.ap.limits())
        return [back, LegShape(0.0, 0.0, max(home.alt - pad.alt, 0.0))]


def _shape(a: Position, b: Position, limits: Limits) -> LegShape:
    """A leg's geometry and the time the reference takes to fly it."""
    dz = b.alt - a.alt
    seconds = Track(a, b, limits).duration()
    return LegShape(horizontal_m(a, b), max(dz, 0.0), max(-dz, 0.0), seconds)
