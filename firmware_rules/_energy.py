"""The energy decision of rules 3 and 5, as pure functions of what the battery really used.

Everything is a fraction of the battery's capacity (0 = empty, 1 = full), so drones with
different batteries, motors and speeds share one policy and each decides from its own numbers.

**Battery left.** :func:`used_fraction` reads one battery sample and returns the most
pessimistic of the estimates it allows: charge drawn over capacity (``current_consumed`` mAh),
energy drawn over capacity (``energy_consumed`` hJ, when the capacity in Wh is known) and
``100 - battery_remaining`` per cent. Unknown fields (-1 on the wire) are ``None`` here.

**Costs.** What legs and rounds cost is measured on one source for a whole flight, the finest
the autopilot offers (:func:`best_source`: energy, else charge, else per cent; read with
:func:`meter`), and every measured cost is the difference of two readings *plus the source's
resolution* (1 % for a per-cent gauge): an upper bound on the true cost, so a coarse gauge
cannot measure a free climb.

**What a drone measures** (:class:`EnergyLog`, fed by the agent at leg boundaries):

- the takeoff: cost per metre of climb (``climb_rate``),
- the level transit from above its pad to its home waypoint i^1: cost per horizontal metre
  (``level_rate``; the climb rate stands in when the transit is too short to measure) and per
  second of flight (``level_power``),
- every round i^1 -> ... -> i^1 it completes: its cost, and at least what the battery left
  that the decision reads (:func:`used_fraction`, the most pessimistic gauge) fell over it.
  Gauges part as the voltage sags (charge against energy; a per cent computed from either),
  and a round is worth what the decision will see it cost, so a drone never plans on
  rounds its own reading of the battery cannot pay for. (When the stand-in's per cent
  came from energy and rounds were metered on charge, the decision's figure fell 1.07x
  the metered round, and the OCU's forecasts built on it promised rounds never flown.)

**Decision at i^1** (:func:`estimate`, :func:`another_round`): another round is flown only if

    have >= round_margin * round + back + reserve

where ``round`` is the most expensive round measured so far in this flight or, before the
first round, a prior from the measured rates applied to the round's legs (each leg costs the
largest of: its flying time, as the agent's own speed profile predicts it (acceleration and
braking included), x level_power x ``CRUISE_POWER``, or without one horizontal x level_rate;
climb x climb_rate; descent x climb_rate — the binding axis sets how long a straight leg
takes), and ``back`` is the flight to its pad and the
landing, costed with the same rates times ``return_factor`` (descending and the slow final
landing take longer than the climb did).

The decision keeps the reserve as long as the next round costs no more than its estimate: the
most expensive round flown, or for the first round the prior, which is safe when a round costs
no more than the measured rates predict. The transit is short and nearly all acceleration
and braking, so a cost per *metre* measured on it runs far too high on long legs (2.5x a flown
round on the stand-in once every leg ends at rest on its vertex: drones that could fly three
rounds came home before the first); a cost per *second* does not, but it is measured slow, and
a multirotor may draw more at cruise than slow: ``CRUISE_POWER`` allows for 1.3x (the stand-in
airframes draw 220 W at cruise, 180 W hovering), which puts the prior at about a flown round.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

MIN_CLIMB_M = 1.0  #: shorter takeoffs give no climb rate
MIN_LEVEL_M = 5.0  #: shorter transits give no level rate (the climb rate stands in)
CRUISE_POWER = 1.3  #: power at cruise over the power measured on the (slow) transit


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """One battery sample; ``None`` where the autopilot does not report a field."""

    remaining_pct: float | None = None
    consumed_mah: float | None = None
    consumed_hj: float | None = None


@dataclass(frozen=True, slots=True)
class LegShape:
    """Geometry of one straight leg: metres flown horizontally, up and down."""

    horizontal: float
    up: float = 0.0
    down: float = 0.0
    seconds: float = 0.0  #: predicted flying time (0: unknown)


@dataclass(frozen=True, slots=True)
class EnergyPolicy:
    """Safety factors of the decision (fractions of capacity and multipliers)."""

    reserve: float = 0.20  #: left in the battery after landing
    round_margin: float = 1.15  #: multiplier on the round estimate
    return_factor: float = 2.0  #: multiplier on the cost of the flight back and landing


@dataclass(frozen=True, slots=True)
class Estimate:
    """What the next round and the way back would cost, and what continuing needs."""

    round: float
    back: float
    need: float
    measured: bool  #: ``round`` comes from a flown round (not the prior)


def used_fraction(
    reading: BatteryReading, *, capacity_mah: float | None = None, capacity_wh: float | None = None
) -> float | None:
    """The most pessimistic used fraction the sample supports, clamped to 0..1; None if none."""
    candidates: list[float] = []
    if reading.consumed_mah is not None and capacity_mah and capacity_mah > 0:
        candidates.append(reading.consumed_mah / capacity_mah)
    if reading.consumed_hj is not None and capacity_wh and capacity_wh > 0:
        candidates.append(reading.consumed_hj / 36.0 / capacity_wh)
    if reading.remaining_pct is not None:
        candidates.append(1.0 - reading.remaining_pct / 100.0)
    finite = [c for c in candidates if math.isfinite(c)]
    if not finite:
        return None
    return min(max(max(finite), 0.0), 1.0)


class Source(enum.Enum):
    """Which battery field costs are measured on."""

    ENERGY = "energy"  #: energy_consumed (hJ) over a known capacity in Wh
    CHARGE = "charge"  #: current_consumed (mAh) over a known capacity in mAh
    PERCENT = "percent"  #: battery_remaining (%)


def best_source(
    reading: BatteryReading, *, capacity_mah: float | None = None, capacity_wh: float | None = None
) -> Source | None:
    """The finest source this sample (and the known capacities) supports."""
    if reading.consumed_hj is not None and capacity_wh and capacity_wh > 0:
        return Source.ENERGY
    if reading.consumed_mah is not None and capacity_mah and capacity_mah > 0:
        return Source.CHARGE
    if reading.remaining_pct is not None:
        return Source.PERCENT
    return None


def meter(
    reading: BatteryReading,
    source: Source,
    *,
    capacity_mah: float | None = None,
    capacity_wh: float | None = None,
) -> tuple[float, float] | None:
    """(used fraction, resolution) on ``source``; None if the sample does not carry it."""
    if source is Source.ENERGY and reading.consumed_hj is not None and capacity_wh:
        return reading.consumed_hj / 36.0 / capacity_wh, 1.0 / (36.0 * capacity_wh)
    if source is Source.CHARGE and reading.consumed_mah is not None and capacity_mah:
        return reading.consumed_mah / capacity_mah, 1.0 / capacity_mah
    if source is Source.PERCENT and reading.remaining_pct is not None:
        return 1.0 - reading.remaining_pct / 100.0, 0.01
    return None


@dataclass(frozen=True, slots=True)
class EnergyLog:
    """What one flight has used so far (fractions, on one source), built up by the agent at
    leg boundaries. ``resolution`` is the source's step, added to every measured cost."""

    start: float | None = None  #: used fraction when the takeoff began
    climbed: float | None = None  #: used fraction when the takeoff ended
    climb_rate: float | None = None  #: per metre of climb
    level_rate: float | None = None  #: per horizontal metre
    level_power: float | None = None  #: per second of the level transit
    home: float | None = None  #: used fraction at the last arrival at i^1
    rounds: tuple[float, ...] = ()
    resolution: float = 0.0
    #: the decision's used fraction (:func:`used_fraction`) at the last arrival at i^1
    home_gauge: float | None = None

    def took_off(self, used: float, resolution: float = 0.0) -> EnergyLog:
        return replace(self, start=used, resolution=resolution)

    def _cost(self, used: float, before: float) -> float:
        return max(used - before, 0.0) + self.resolution

    def climb_done(self, used: float, climb_m: float) -> EnergyLog:
        rate = None
        if self.start is not None and climb_m >= MIN_CLIMB_M:
            rate = self._cost(used, self.start) / climb_m
        return replace(self, climbed=used, climb_rate=rate)

    def at_home(
        self, used: float, transit_m: float = 0.0, transit_s: float = 0.0,
        gauge: float | None = None,
    ) -> EnergyLog:  # fmt: skip
        """An arrival at i^1: the first one closes the transit, later ones close a round.
        ``gauge``: the decision's used fraction now; a round costs at least its fall."""
        if self.home is None:
            rate, power = self.level_rate, self.level_power
            if self.climbed is not None and transit_m >= MIN_LEVEL_M:
                rate = self._cost(used, self.climbed) / transit_m
                if transit_s > 0.0:
                    power = self._cost(used, self.climbed) / transit_s
            return replace(self, home=used, level_rate=rate, level_power=power, home_gauge=gauge)
        cost = self._cost(used, self.home)
        if gauge is not None and self.home_gauge is not None:
            cost = max(cost, gauge - self.home_gauge)
        return replace(self, home=used, rounds=(*self.rounds, cost), home_gauge=gauge)


def leg_cost(
    shape: LegShape, *, level_rate: float, climb_rate: float, level_power: float | None = None
) -> float:
    """Cost of one straight leg from the measured rates: its binding axis sets its duration."""
    level = shape.horizontal * level_rate
    if level_power is not None and shape.seconds > 0.0:
        level = shape.seconds * level_power * CRUISE_POWER
    return max(level, shape.up * climb_rate, shape.down * climb_rate)


def estimate(
    log: EnergyLog,
    policy: EnergyPolicy,
    *,
    round_legs: Sequence[LegShape],
    back_legs: Sequence[LegShape],
) -> Estimate | None:
    """The estimate at i^1, or None if this flight has measured nothing to base it on."""
    climb = log.climb_rate if log.climb_rate is not None else log.level_rate
    level = log.level_rate if log.level_rate is not None else climb
    if climb is None or level is None:
        if not log.rounds:
            return None
        # no per-metre rates (e.g. no takeoff seen): the way back costs at most a round
        rnd = max(log.rounds)
        back = rnd
    else:
        power = log.level_power
        prior = sum(
            leg_cost(s, level_rate=level, climb_rate=climb, level_power=power) for s in round_legs
        )
        rnd = max(log.rounds) if log.rounds else prior
        back = policy.return_factor * sum(
            leg_cost(s, level_rate=level, climb_rate=climb, level_power=power) for s in back_legs
        )
    need = policy.round_margin * rnd + back + policy.reserve
    return Estimate(round=rnd, back=back, need=need, measured=bool(log.rounds))


def another_round(have: float | None, est: Estimate | None) -> bool:
    """Rule 3 (True) or rule 5 (False). Unknown energy never buys another round."""
    if have is None or est is None:
        return False
    return have >= est.need


def preflight_ok(have: float | None, policy: EnergyPolicy, last: Estimate | None = None) -> bool:
    """Whether a launch makes sense. Without history: more than the reserve. With the estimate
    of a previous flight: enough to fly out (about ``back / return_factor``) and then still
    meet that estimate's need at i^1, so a drone that could not fly one round stays down."""
    if have is None:
        return False
    if last is None:
        return have > policy.reserve
    return have >= last.need + last.back / max(policy.return_factor, 1.0)
