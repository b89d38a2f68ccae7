"""The mission's safe profile: the autopilot parameters that decide what it does on its own.

The certificate covers the legs the agent flies. ArduCopter has its own ideas when something
goes wrong: with its default parameters (read from ArduCopter 4.5.5 SITL) a lost RC signal
(``FS_THR_ENABLE`` = 1), a dead-reckoning GPS loss (``FS_DR_ENABLE`` = 2) and a fence breach
(``FENCE_ACTION`` = 1) each start an RTL, which flies straight home at ``RTL_ALT``: across other
drones' legs, on no certified path. Each :class:`Rule` says what the mission needs of one
parameter, what ``correct`` mode sets it to (None: only the operator can say, e.g. the
battery's capacity) and why. The failsafe choices, per failsafe:

- ground link lost (``FS_GCS_ENABLE`` 0), RC lost (``FS_THR_ENABLE`` 0), battery low
  (``BATT_FS_LOW_ACT`` 0): nothing. The agent flies its certified cycle without the OCU or a
  pilot (the method needs neither), and its energy rule brings it home on certified legs
  before the battery is low.
- battery critical (``BATT_FS_CRT_ACT`` 0 or 1), no position estimate (``FS_EKF_ACTION`` 1 or
  3), GPS lost while dead reckoning (``FS_DR_ENABLE`` 0 or 1): land where it is. No certified
  path can be held then; a landing goes down, never across.
- fence breach (``FENCE_ACTION`` 2 or 4): land or brake where it is — never RTL. Each drone's
  fence (``FENCE_ENABLE`` 1, ``FENCE_TYPE`` 5: ceiling and polygon, uploaded at each launch by
  :mod:`ocu.preflight.fence`) lies the plan's requirement outside its cell's legs and pads, so
  the drone is that clear of every leg of its cell where it stops.

Parameter values are ArduPilot's: the value itself as a float (an INT8 of 1 is 1.0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from firmware_rules._autopilot import SETPOINT_HZ
from ocu.config import MissionConfig
from ocu.safety.fence import ceiling_m

CM = 100.0  #: ArduPilot's speeds are in cm/s


@dataclass(frozen=True, slots=True)
class Rule:
    """What one parameter must hold (any of ``allowed``, or within ``at_least``..``at_most``;
    none of them: shown, never judged)."""

    name: str
    why: str
    allowed: tuple[float, ...] = ()
    at_least: float | None = None
    at_most: float | None = None
    fix: float | None = None  #: what ``correct`` mode sets; None: only the operator can

    @property
    def judged(self) -> bool:
        return bool(self.allowed) or self.at_least is not None or self.at_most is not None

    def holds(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.allowed and not any(math.isclose(value, a, abs_tol=1e-6) for a in self.allowed):
            return False
        if self.at_least is not None and value < self.at_least - 1e-6:
            return False
        return self.at_most is None or value <= self.at_most + 1e-6

    def wants(self) -> str:
        """What it must be, as the operator reads it: ``0``, ``one of 0, 1``, ``>= 800``."""
        parts = []
        if self.allowed:
            values = ", ".join(f"{a:g}" for a in self.allowed)
            parts.append(values if len(self.allowed) == 1 else f"one of {values}")
        if self.at_least is not None:
            parts.append(f">= {self.at_least:g}")
        if self.at_most is not None:
            parts.append(f"<= {self.at_most:g}")
        return " and ".join(parts) or "shown only"

    def json(self) -> dict[str, Any]:
        return {"name": self.name, "wants": self.wants(), "fix": self.fix, "why": self.why}


#: parameters read and shown beside the judged ones (what the operator should see)
SHOWN: tuple[tuple[str, str], ...] = (
    ("FS_GCS_TIMEOUT", "seconds of ground-link silence before FS_GCS_ENABLE acts"),
    ("FS_OPTIONS", "failsafe option bits"),
    ("RTL_ALT", "an RTL's altitude (cm): no failsafe of this profile starts one"),
    ("RTL_ALT_FINAL", "where an RTL ends (cm above home)"),
    ("LAND_SPEED", "the last stage of a landing (cm/s)"),
    ("BATT_LOW_VOLT", "low-battery voltage"),
    ("BATT_CRT_VOLT", "critical-battery voltage"),
)


def safe_profile(config: MissionConfig) -> list[Rule]:
    """The rules for ArduCopter 4.5 flying ``config``'s plan (judged ones first)."""
    ceiling = ceiling_m(config)
    inside = config.separation_m + config.corridor_m  #: a corridor's edge to the fence
    rules = [
        Rule("FS_GCS_ENABLE", "the agent flies its certified cycle without the OCU; on a lost "
             "ground link ArduCopter would RTL, SmartRTL or land across other drones' legs",
             allowed=(0,), fix=0),
        Rule("FS_THR_ENABLE", "no RC transmitter flies a swarm; on a lost RC signal ArduCopter "
             "would RTL straight home at RTL_ALT across other drones' legs",
             allowed=(0,), fix=0),
        Rule("BATT_FS_LOW_ACT", "the agent's energy rule returns on certified legs before the "
             "battery is low; an RTL or landing from a leg would not",
             allowed=(0,), fix=0),
        Rule("BATT_FS_CRT_ACT", "a critical battery cannot make it home: nothing or land where "
             "it is, never RTL (2-6)", allowed=(0, 1), fix=1),
        Rule("FS_EKF_ACTION", "without a position estimate no certified path can be held: land "
             "where it is (2, AltHold, drifts with the wind)", allowed=(1, 3), fix=1),
        Rule("FS_DR_ENABLE", "GPS lost while dead reckoning: land where it is, never RTL (2-6; "
             "ArduCopter's default is 2)", allowed=(0, 1), fix=1),
        Rule("FENCE_ENABLE", "the OCU gives each drone a fence around its cell and pads "
             "(ocu.safety.fence): off, nothing stops a drone that leaves them",
             allowed=(1,), fix=1),
        Rule("FENCE_TYPE", "the altitude ceiling and the uploaded polygon (1 + 4); the circle "
             "(2) is FENCE_RADIUS around home, which need not hold the cell", allowed=(5,),
             fix=5),
        Rule("FENCE_ACTION", "a drone outside its fence is the requirement clear of its cell's "
             "legs: land (2) or brake (4) there; 1, 3 and 5 start an RTL or SmartRTL back across "
             "the legs, 0 only reports", allowed=(2, 4), fix=2),
        Rule("FENCE_MARGIN", f"ArduCopter's avoidance slows a drone this far inside the fence; "
             f"the corridor's edge is {inside:g} m inside it, so more would bend a certified "
             "path", at_most=inside, fix=min(2.0, inside)),
        Rule("FENCE_ALT_MAX", f"the high waypoints fly at {config.high_m:g} m with a "
             f"{config.corridor_m:g} m corridor: a lower altitude fence would fire on a "
             "certified leg", at_least=config.high_m + config.corridor_m, fix=ceiling),
        Rule("WPNAV_SPEED", f"the agent's reference is capped at it, and the schedule's phases "
             f"(its stagger, every relaunch and swap) hold only while every drone flies the "
             f"plan's {config.cruise_speed_mps:g} m/s: slower, legs take longer than the time "
             "division assumes; faster, its rounds are shorter and it drifts off its phase",
             allowed=(config.cruise_speed_mps * CM,), fix=config.cruise_speed_mps * CM),
        Rule("WPNAV_SPEED_UP", f"the plan climbs at {config.climb_speed_mps:g} m/s (its phases "
             "hold only at the plan's speeds)", allowed=(config.climb_speed_mps * CM,),
             fix=config.climb_speed_mps * CM),
        Rule("WPNAV_SPEED_DN", f"the plan descends at {config.descent_speed_mps:g} m/s (its "
             "phases hold only at the plan's speeds)", allowed=(config.descent_speed_mps * CM,),
             fix=config.descent_speed_mps * CM),
        Rule("WPNAV_ACCEL", f"every leg starts and ends at rest: the plan's leg times (its "
             f"phases, revisits and energy) speed up and brake at {config.accel_mps2:g} m/s/s, "
             "and the agent's reference keeps to it", allowed=(config.accel_mps2 * CM,),
             fix=config.accel_mps2 * CM),
        Rule("WPNAV_JERK", f"the plan's leg times ramp the acceleration at "
             f"{config.jerk_mps3:g} m/s/s/s (its phases hold only at the plan's)",
             allowed=(config.jerk_mps3,), fix=config.jerk_mps3),
        Rule("ANGLE_MAX", "the corridor was measured at ArduCopter's default 30 degree lean; "
             "less authority against the wind widens it", at_least=3000, fix=3000),
        Rule("GUID_TIMEOUT", f"the agent sends {SETPOINT_HZ:g} setpoints/s: a shorter timeout "
             "stops the drone between two of them; a longer one lets the reference run on "
             "past a leg's end for longer if the agent dies",
             at_least=3.0 / SETPOINT_HZ, at_most=3.0, fix=3.0),
        Rule("BATT_MONITOR", "no battery monitor (0): the agent cannot judge its energy",
             at_least=1),
        Rule("BATT_CAPACITY", "the agent's energy rule reads the battery's capacity (mAh) "
             "here: set the real battery's", at_least=1),
    ]  # fmt: skip
    return rules + [Rule(name, why) for name, why in SHOWN]
