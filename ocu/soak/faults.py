"""The soak's fault plan: what happens when, drawn once from a seed so a run can be repeated.

Times are simulated seconds from the start of the run. Nothing is synchronised: every drone is
launched on its own at a random instant, and faults land at random instants in between.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass
from typing import Literal

Kind = Literal["launch", "kill", "link_cut", "link_loss", "ocu_kill"]


@dataclass(frozen=True, slots=True)
class Action:
    at_s: float  #: simulated time
    kind: Kind
    drone: int | None = None  #: swarm ID the action is aimed at (its current airframe)
    seconds: float = 0.0  #: how long a link fault lasts (simulated) or the OCU stays down (wall)
    percent: float = 0.0  #: packet loss of a link_loss

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        return {
            k: v
            for k, v in d.items()
            if v is not None and not (k in ("seconds", "percent") and v == 0.0)
        }


@dataclass(frozen=True, slots=True)
class FaultRates:
    """How many of each fault a run gets (spread over its simulated time)."""

    kills: int = 1
    link_cuts: int = 2
    lossy_links: int = 2
    loss_percent: float = 30.0
    ocu_kills: int = 1
    launch_window_s: float = 120.0  #: drones launch at random within this window
    link_fault_s: tuple[float, float] = (20.0, 90.0)
    ocu_down_s: tuple[float, float] = (1.0, 4.0)  #: wall seconds the OCU stays dead


def fault_plan(
    *, drones: int, sim_s: float, round_s: float, rates: FaultRates, seed: int
) -> list[Action]:
    """Launches and faults, in time order. Kills are a round apart (coverage is measured for
    the round after each loss) and never in the last round (so its coverage can be judged)."""
    rng = random.Random(seed)
    w = rates.launch_window_s
    out = [Action(rng.uniform(0.0, w), "launch", d) for d in range(drones)]
    busy_from = w + round_s  # everyone is on its cycle by then
    room = sim_s - busy_from - 1.25 * round_s - 0.3 * round_s
    kill_slots = int(room // (1.5 * round_s)) + 1 if room >= 0 else 0
    for i in range(min(rates.kills, kill_slots)):
        t = busy_from + (i + rng.uniform(0.0, 0.2)) * 1.5 * round_s
        out.append(Action(t, "kill", rng.randrange(drones)))
    span = max(1.0, sim_s - busy_from)
    for kind, count in (("link_cut", rates.link_cuts), ("link_loss", rates.lossy_links)):
        for _ in range(count):
            seconds = rng.uniform(*rates.link_fault_s)
            pct = rates.loss_percent if kind == "link_loss" else 0.0
            at = busy_from + rng.uniform(0.0, span * 0.8)
            out.append(Action(at, kind, rng.randrange(drones), seconds, pct))  # type: ignore[arg-type]
    for _ in range(rates.ocu_kills):
        out.append(
            Action(
                w * 0.5 + rng.uniform(0.0, max(1.0, sim_s - w)),
                "ocu_kill",
                seconds=rng.uniform(*rates.ocu_down_s),
            )
        )
    return sorted(out, key=lambda a: a.at_s)
