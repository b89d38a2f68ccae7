"""The recharge rotation (Algorithm 1, steps 7-8): persistent flight through recharges.

With persistent flying on, a drone that landed on its pad is flown again at its phase, by the
first charged airframe: a **spare** standing charged at the site takes its swarm ID and
launches so that it reaches i^1 one round after the tired airframe left it (the paper's
"replace with the same ID", planned ahead: the tired airframe is on its pad by then), and the
tired one goes to a charger and becomes a spare; with no spare ready, its own airframe is
charged and relaunched at its phase. Each airframe charges for its used share of
``airframe.charge_s``.

The **stagger** (:mod:`ocu.planning.rotation`): every second, each drone's departure is
forecast from what its agent reports (battery left, the cost of a round, what another round
needs) and its i^1 passes; when two neighbours would be away so close together that a vertex
they share misses two passes in a row, the one leaving first is told to land at an earlier
pass (a STOP for that drone alone: it lands at its next pass home). The onboard energy
decision stays the last word: a drone that must land, lands. What cannot be kept apart is
forecast and raised as an alarm.

An airframe whose full battery cannot fly one round with the reserve (the figures its agent
reported: what another round needs at i^1 and the way out) is refused once, saying so, and not
asked again until the plan changes or the operator launches it.

Only from its certified pad (or a few metres off it, wind and GPS, when the launch path from
there clears every other drone's legs): a drone that landed anywhere else (land-now, a
failsafe, a pilot, a forged command) is held, said once, until the operator carries it to its
pad and launches it.
Nothing is relaunched while STOP or a launch hold is in force, nor a drone the operator holds.
Time comes from the launch queue's clock (wall seconds; mission seconds are ``time_scale``
times longer).
"""

from __future__ import annotations

import json
import logging
import math
import time
from concurrent.futures import Executor
from typing import Any

from firmware_rules import STOP, AgentState, EnergyPolicy
from ocu.bus import PlanChanged
from ocu.errors import OcuError
from ocu.fleet.airframe import Airframe
from ocu.fleet.fleet import Fleet
from ocu.planning.endurance import access_seconds, cell_pattern, shapes, shared_passes, sortie
from ocu.planning.rotation import (
    ROUNDS_EPS,
    Alone,
    Duty,
    IndexFn,
    Pattern,
    SharedPasses,
    departure_s,
    neighbours,
    rotation,
    unvisited,
)
from ocu.service.agents import AgentLink
from ocu.service.bindings import Bindings
from ocu.service.events import EventLog
from ocu.service.launch_queue import LaunchQueue
from ocu.service.launch_site import LaunchSite
from ocu.service.maintenance import Recharger
from ocu.service.planbook import PlanBook
from ocu.store import Database

log = logging.getLogger("ocu.recharge")

RECHARGE_RETRY_S = 30.0  #: ask the maintenance site again if the battery has not filled
CHARGED_PCT = 95  #: battery at or above this: charged, flown again
COSTS_META = "measured_round_costs"  #: database meta key of _costs' figures
COSTS_SAVED_AT = 0.005  #: a measured figure that moved this much (of a battery) is saved again
PERIOD_META = "rotation_period"  #: database meta key of the patterns' sortie length in force
NEAR_PAD_M = 5.0  #: landed this close to its pad, it flies again from there if that path clears
STAGGER_EVERY_S = 1.0  #: how often the departures are forecast and staggered (mission s)
#: ... but at most this share of a core (a large swarm at a high speedup staggers less often;
#: bench/rotation.py: 1000 flying drones take ~0.04 s of CPU a stagger)
STAGGER_SHARE = 0.1
PERIOD_HOLD_ROUNDS = 3  #: a new shortest sortie is taken for the patterns once it stood this long
TOO_LOW = "battery too low to launch"  #: the agent's refusal of a launch it cannot fly


def _rounds_from(left: float | None, round_cost: float, need: float) -> float:
    """How many more rounds ``left`` (a fraction of the battery) flies at these costs."""
    if round_cost <= 0.0:
        return math.inf
    return ((1.0 if left is None else left) - need) / round_cost


class RechargePolicy:
    def __init__(
        self, *, queue: LaunchQueue, bindings: Bindings, planbook: PlanBook, db: Database,
        events: EventLog, site: LaunchSite, recharger: Recharger, pool: Executor,
        persistent: bool, fleet: Fleet | None = None, agents: AgentLink | None = None,
    ) -> None:  # fmt: skip
        self.persistent = persistent  #: off: landed drones stay landed
        self.queue, self.bindings, self.planbook, self.db = queue, bindings, planbook, db
        self.events, self.site, self.recharger, self._pool = events, site, recharger, pool
        self.fleet, self.agents = fleet, agents
        self.asked: dict[int, float] = {}  #: drone -> when its recharge was last asked for
        self._asked_pct: dict[int, int] = {}  #: drone -> its battery then (or since, filling)
        self._off_pad_said: set[int] = set()  #: drones held off their pads, alarm raised
        self.unfit: dict[int, dict[str, Any]] = {}  #: sysid -> why it cannot fly a round
        self.charging: dict[int, float] = {}  #: sysid of a spare -> when sent to a charger
        #: drone -> (when, airframe) told to land at its next pass: the airframe's, not the
        #: ID's (a replacement for a lost one told home is judged anew: kept as told, the
        #: soak's drone 16 flew past its slot to an energy landing beside its neighbour's)
        self.told: dict[int, tuple[float, int]] = {}
        #: drone -> (the spare the crew carries to its pad, when asked)
        self._bringing: dict[int, tuple[int, float]] = {}
        self.left_at: dict[int, float] = {}  #: drone -> when its ID left its cycle
        self.forecast: dict[int, Duty] = {}  #: drone -> its planned departure and return
        self._alone_said: dict[tuple[int, int], float] = {}
        self._stagger_at = 0.0
        self._stagger_cost = 0.0  #: CPU seconds a stagger takes (smoothed)
        #: airframe -> (round cost, need) its agent measured on its last flight (_costs)
        self._measured_costs: dict[int, tuple[float, float]] = {
            int(k): (float(v[0]), float(v[1]))
            for k, v in json.loads(db.get_meta(COSTS_META) or "{}").items()
        }
        self._free: list[float] = []  #: when each free airframe is charged (last stagger)
        #: the patterns' sortie length in force (rounds, since) and one waiting to be taken
        self._period: tuple[int, float] | None = self._kept_period()
        self._period_next: tuple[int, float] | None = None
        self._plan_changed()

    def _kept_period(self) -> tuple[int, float] | None:
        """The sortie length the patterns had before a restart of the OCU, for this plan.
        Taken afresh from the first reading after a restart, it changed every slot: the
        8-hour soak's drones 10, 17 and 18 were told home two and three rounds after their
        last departure instead of four, and their vertices waited 1.6 rounds."""
        try:
            kept = json.loads(self.db.get_meta(PERIOD_META) or "null")
            if kept is None or kept["plan"] != self.planbook.plan_id:
                return None
            return (int(kept["rounds"]), float(kept["since"]))
        except (ValueError, KeyError, TypeError):
            return None  # (unreadable: taken afresh, as on a new plan)

    def _hold_period(self, period: tuple[int, float]) -> None:
        """Hold ``period``; a change of the length held is said (the first reading of a plan
        is not news: said, it was an event of every idle start)."""
        if self._period is not None and self._period[0] != period[0]:
            self.events.emit(
                "info", "rotation",
                f"recharge rotation: sorties of {period[0]} round(s), the weakest airframe's; "
                f"each ID leaves its cycle at one pass in {period[0] + 1} (its slot)",
                data={"sortie_rounds": period[0]},
            )  # fmt: skip
        self._period = period
        self.db.set_meta(
            PERIOD_META,
            json.dumps({"plan": self.planbook.plan_id, "rounds": period[0], "since": period[1]}),
        )

    # -- plan and passes ---------------------------------------------------------------------
    def _plan_changed(self) -> None:
        mission = self.planbook.mission
        self._judges: dict[int, SharedPasses] = shared_passes(mission.plan, mission.schedule)
        self._wall_judges: dict[int, tuple[float, SharedPasses]] = {}  #: (at the rate, judge)
        self._patterns: dict[tuple[int, int], Pattern | None] = {}
        self._access: tuple[object, dict[int, float]] = (None, {})  #: (mission, drone -> s)
        af = mission.plan.config.airframe
        access = access_seconds(mission.plan)  # one drone per cell: its drones fly alike
        profile = {
            c.index: sortie(
                shapes(mission.plan, c.first_drone, mission.schedule, access),
                battery_wh=af.battery_wh, power_w=af.power_w, climb_power_w=af.climb_power_w,
                climb_speed_mps=mission.plan.config.climb_speed_mps,
            )
            for c in mission.plan.cells
        }  # fmt: skip
        self._profile_rounds = max(1, min(x.rounds for x in profile.values()))
        #: per cell, what a round costs and another needs by the airframe profile (_costs)
        self._profile_costs = {c: (x.round_cost, x.need) for c, x in profile.items()}

    def on_plan(self, event: PlanChanged) -> None:
        self._plan_changed()
        self.unfit.clear()  # a new plan or an edit: another round, asked again
        self._period = self._period_next = None  # (its rounds are another plan's)
        if event.cause == "new":
            self.asked.clear()
            self._off_pad_said.clear()
            self.told.clear()
            self.left_at.clear()
            self._bringing.clear()
            self.forecast = {}

    def _round_wall(self, drone: int) -> float:
        return self.queue.phases.round_wall(drone)

    # -- the tick ----------------------------------------------------------------------------
    def tick(self) -> None:
        q = self.queue
        if not self.persistent or q.stopping or q.launch_hold() is not None:
            return
        now = q.clock()
        # the ID away longest first: it takes the first spare charged (in drone order, the
        # soak's drone 16 waited 2.45 rounds on its own airframe while five spares charged
        # meanwhile went to IDs that had left after it)
        landed = []
        for d, sysid in self.bindings.items():
            af = q.drones.airframe(d)
            if af is not None and not af.lost and af.agent.state is AgentState.LANDED:
                landed.append((self.left_at.get(d, now), d, sysid, af))
        for _, d, sysid, af in sorted(landed, key=lambda x: (x[0], x[1])):
            if q.queued(d) or d in q.held:
                continue
            if d in self._bringing:  # its airframe is being carried off its pad
                self._swap(d, sysid, now)
                continue
            if not self._on_its_pad(d, sysid):
                continue
            self._landed(d, sysid, af, now)
        if now - self._stagger_at >= self._stagger_every():
            self._stagger_at = now
            self._charge_spares()
            began = time.thread_time()  # its own CPU, not time spent waiting for the GIL
            try:
                self.stagger(now)
            except Exception:
                log.exception("stagger")
            cost = time.thread_time() - began
            self._stagger_cost += 0.2 * (cost - self._stagger_cost)  # smoothed

    def _stagger_every(self) -> float:
        """Wall seconds between staggers: each mission second, but at most STAGGER_SHARE of a
        core, and at least 20 times a round (an early landing is told before its pass)."""
        q = self.queue
        base = STAGGER_EVERY_S / max(q.time_scale, 1.0)
        if not self.planbook.mission.plan.drones:
            return base
        cap = self._round_wall(0) / 20.0
        return max(base, min(self._stagger_cost / STAGGER_SHARE, cap))

    def _landed(self, d: int, sysid: int, af: Airframe, now: float) -> None:
        """Drone d's airframe is on its pad: a spare takes its ID, or it charges and flies."""
        q = self.queue
        self.told.pop(d, None)
        self.left_at.setdefault(d, now)
        if self._swap(d, sysid, now):
            return
        if sysid in self.unfit:
            return
        asked = self.asked.get(d)
        pct = af.battery_pct or 0
        stalled = asked is not None and pct <= self._asked_pct.get(d, 0)
        if asked is None or (stalled and now - asked > RECHARGE_RETRY_S / q.time_scale):
            self._pool.submit(self._recharge, d, sysid, asked is None)
            self.asked[d] = now
            self._asked_pct[d] = pct
            return
        if pct > self._asked_pct.get(d, 0):  # filling: the charger has it
            self.asked[d], self._asked_pct[d] = now, pct
        if (af.battery_pct or 0) >= CHARGED_PCT:
            if not self._fit(d, sysid, af):
                return
            self.asked.pop(d, None)
            due = self.next_phase(d, now)
            if q.schedule(d, due, "relaunch after recharge") is not None:
                text = f"drone {d} relaunches {self._when(d, due, now)}"
                self.events.emit("info", "relaunch", text, drone=d, sysid=sysid)

    def _swap(self, drone: int, tired: int, now: float) -> bool:
        """Give drone ``drone``'s ID to a charged spare: one whose launch from where it stands
        clears every other drone's legs, or else one the crew carries to the drone's pad (the
        tired airframe to a charger first). True once a spare is bound or being carried."""
        carrying = self._bringing.get(drone)
        if carrying is not None:
            return self._carried(drone, tired, carrying, now)
        fit = []
        promised = {s for s, _ in self._bringing.values()}
        for sysid, af in self._spares():
            if sysid in promised:
                continue  # being carried to another drone's pad
            if not self._fit(None, sysid, af):
                continue  # refused (once): its battery cannot fly a round
            under = self.site.pad_under(sysid)
            if under is not None and under != drone:
                continue  # carried to another drone's pad: kept for that drone
            fit.append(sysid)
            path = self.site.path(drone, sysid)
            # only from the drone's own pad: launches from elsewhere are not time-divided
            # against each other (two spares from the site came within 0.19 m at L in the
            # 8-hour soak), the pads' access legs are
            if path is None or not path.from_pad:
                continue
            self._bind_spare(drone, sysid, tired, path.seconds, path.describe(), now)
            self._pool.submit(self._to_charger, tired)
            return True
        if not fit:
            return False
        spare = fit[0]  # carried to the pad
        self._bringing[drone] = (spare, now)
        self.charging[tired] = now
        lat, lon, _ = (float(x) for x in self.planbook.mission.plan.pads_geodetic()[drone])
        self._pool.submit(self._carry, tired, spare, lat, lon)
        self.events.emit(
            "info", "swap_carry",
            f"drone {drone}: carry charged airframe {spare} to its pad "
            f"({self.site.pad_text(drone)}) once airframe {tired} is off it to a charger: a spare "
            "launches from its drone's pad only (time-divided with the other pads)",
            drone=drone, sysid=spare,
            data={"tired": tired},
        )  # fmt: skip
        return True

    def _carried(self, drone: int, tired: int, carrying: tuple[int, float], now: float) -> bool:
        spare, asked = carrying
        af = self.fleet.get(spare) if self.fleet is not None else None
        if af is None or af.lost or self.bindings.drone_of(spare) is not None:
            self._bringing.pop(drone, None)  # gone or taken: choose again
            return False
        if self.site.pad_under(spare) != drone or self.site.pad_under(tired) == drone:
            if now - asked > RECHARGE_RETRY_S / self.queue.time_scale:  # ask the crew again
                lat, lon, _ = (float(x) for x in self.planbook.mission.plan.pads_geodetic()[drone])
                self._bringing[drone] = (spare, now)
                self._pool.submit(self._carry, tired, spare, lat, lon)
            return True
        path = self.site.path(drone, spare)
        if path is None:
            return True
        self._bringing.pop(drone, None)
        self._bind_spare(drone, spare, tired, path.seconds, path.describe(), now)
        return True

    def _bind_spare(
        self, drone: int, sysid: int, tired: int, access_s: float, how: str, now: float
    ) -> None:
        with self.queue.lock:
            self.bindings.bind(drone, sysid)
            self.queue.cancel("swapped", [drone])
        self.charging.pop(sysid, None)
        self.charging[tired] = now
        self.asked.pop(drone, None)
        due = self.next_phase(drone, now, access_s=access_s)
        self.queue.schedule(drone, due, "swap")
        self.queue.prepare_ahead(drone)  # its preflight and table now: it leaves on time
        self.events.emit(
            "info", "swap",
            f"drone {drone}: charged airframe {sysid} takes its ID, launching "
            f"{self._when(drone, due, now)}; airframe {tired} goes to a charger ({how})",
            drone=drone, sysid=sysid,
            data={"tired": tired, "due_in_s": round(self.queue.mission_s(due - now), 1),
                  "behind_s": round(self.queue.phases.behind_s(drone), 1)},
        )  # fmt: skip

    def _when(self, drone: int, due: float, now: float) -> str:
        """When a launch timed on the drone's phase leaves, as the operator is told."""
        behind = self.queue.phases.behind_s(drone)
        if behind > 0.0:
            return (
                f"now, {behind:.0f} s behind its phase (ready a little too late for it: a "
                "round later, its vertices would wait two; its next launch takes the phase back)"
            )
        wait = self.queue.mission_s(due - now)
        return f"in {wait:.0f} s, to reach its first waypoint at its phase"

    def _carry(self, tired: int, spare: int, lat: float, lon: float) -> None:
        try:
            self.recharger.carry(tired=tired, spare=spare, lat=lat, lon=lon)
        except Exception:
            log.exception("carrying airframe %d to a pad", spare)

    def _spares(self, *, charged: bool = True) -> list[tuple[int, Airframe]]:
        """Unbound airframes on the ground, heard, not refused (``charged``: and charged);
        fullest first."""
        if self.fleet is None:
            return []
        out = []
        for sysid, af in list(self.fleet.airframes.items()):
            if self.bindings.drone_of(sysid) is not None or af.lost or sysid in self.unfit:
                continue
            if af.armed or af.agent.state is None or not af.agent.state.on_ground:
                continue
            if charged and (af.battery_pct or 0) < CHARGED_PCT:
                continue
            out.append((sysid, af))
        out.sort(key=lambda x: (-(x[1].battery_pct or 0), x[0]))
        return out

    def _charge_spares(self) -> None:
        """A spare standing low (it came back from a sortie on another pad): to a charger."""
        for sysid, af in self._spares(charged=False):
            if (af.battery_pct or 0) < CHARGED_PCT and sysid not in self.charging:
                self.charging[sysid] = self.queue.clock()
                self._pool.submit(self._to_charger, sysid)

    def _fit(self, drone: int | None, sysid: int, af: Airframe) -> bool:
        """Can this charged battery fly one round? Its agent's figures from its last flight
        (what another round needs at i^1, and the way out) against what the autopilot says the
        battery holds now; said once."""
        a = af.agent
        if a.energy_need is None or a.energy_back is None or af.battery_pct is None:
            return True
        ret = max(EnergyPolicy().return_factor, 1.0)
        need = a.energy_need + a.energy_back / ret  # the agent's own launch check
        have = af.battery_pct / 100.0
        if have >= need or not math.isfinite(need):
            return True
        self.refuse(sysid, drone, need=need, have=have)
        return False

    def refuse(self, sysid: int, drone: int | None, *, need: float, have: float) -> None:
        """Airframe ``sysid`` cannot fly one round: refused once, with the figures."""
        if sysid in self.unfit:
            return
        self.unfit[sysid] = {"need": round(need, 4), "have": round(have, 4), "drone": drone}
        who = f"airframe {sysid}" + (f" (drone {drone})" if drone is not None else "")
        self.events.emit(
            "alarm", "cannot_fly",
            f"{who} cannot fly one round with the reserve: the launch and a round need "
            f"{need:.0%} of its battery, and charged it holds {have:.0%}. It is not launched "
            "again: fit a bigger battery, or fly a plan with a shorter round",
            drone=drone, sysid=sysid, data={"need": round(need, 4), "have": round(have, 4)},
        )  # fmt: skip

    def on_launch_failed(self, drone: int, reason: str) -> None:
        """A launch its agent refused for energy: that airframe is refused, once."""
        if TOO_LOW not in reason:
            return
        sysid = self.bindings.sysid_of(drone)
        af = self.queue.drones.airframe(drone)
        a = af.agent if af is not None else None
        need = float("nan")
        if a is not None and a.energy_need is not None and a.energy_back is not None:
            need = a.energy_need + a.energy_back / max(EnergyPolicy().return_factor, 1.0)
        pct = af.battery_pct if af is not None else None
        self.refuse(sysid, drone, need=need, have=float("nan") if pct is None else pct / 100.0)

    def release(self, sysids: list[int]) -> None:
        """The operator launches these airframes: asked again."""
        for s in sysids:
            self.unfit.pop(s, None)

    def _on_its_pad(self, drone: int, sysid: int) -> bool:
        away = self.site.away_from_pad_m(drone, sysid)
        if away is None:
            return False  # not known yet: asked again next tick
        if away == 0.0 or (away <= NEAR_PAD_M and self._clear_from_here(drone, sysid)):
            self._off_pad_said.discard(drone)
            return True
        self.queue.hold([drone])
        if drone not in self._off_pad_said:
            self._off_pad_said.add(drone)
            self.events.emit(
                "alarm", "landed_off_pad",
                f"drone {drone} (airframe {sysid}) landed {away:.0f} m from its pad: it is not "
                f"relaunched from there (no certified path). Carry it to its pad "
                f"({self.site.pad_text(drone)}) and launch it", drone=drone, sysid=sysid,
            )  # fmt: skip
        return False

    def _clear_from_here(self, drone: int, sysid: int) -> bool:
        """A landing a little off its pad (wind, GPS): flown again from there when that launch
        path is certified clear (judged as a launch off its pad)."""
        path = self.site.path(drone, sysid)
        return path is not None and path.ok

    def _recharge(self, drone: int, sysid: int, say: bool = True) -> None:
        who = f"drone {drone} (airframe {sysid})"
        try:
            done = self.recharger.recharge(sysid)
        except Exception as exc:
            log.exception("recharge of airframe %d", sysid)
            self.events.emit(
                "warning", "recharge", f"{who}: recharge failed: {exc}", drone=drone, sysid=sysid
            )
            return
        if done and say:
            self.events.emit(
                "info", "recharge", f"{who} charging at the maintenance site",
                drone=drone, sysid=sysid,
            )  # fmt: skip

    def _to_charger(self, sysid: int) -> None:
        try:
            done = self.recharger.to_charger(sysid)
        except Exception:
            log.exception("airframe %d to a charger", sysid)
            done = False
        if not done:
            self.charging.pop(sysid, None)  # asked again when it is seen low
            return
        self.events.emit(
            "info", "recharge", f"airframe {sysid} on a charger (a spare)", sysid=sysid
        )

    def next_phase(self, drone: int, now: float, *, access_s: float | None = None) -> float:
        """See :meth:`LaunchQueue.next_phase`."""
        return self.queue.next_phase(drone, now, access_s=access_s)

    # -- the stagger -------------------------------------------------------------------------
    def duties(self, now: float) -> dict[int, Duty]:
        """Every drone as the rotation sees it, on the wall clock."""
        q = self.queue
        out: dict[int, Duty] = {}
        for d, sysid in self.bindings.items():
            af = q.drones.airframe(d)
            if af is None or d in q.held:
                continue  # (a drone the operator holds or stopped is not the rotation's)
            t = self._round_wall(d)
            seen = q.phases.last(d)
            a = af.agent
            on_cycle = seen is not None and not q.phases.arriving(d)  # (not on its way out)
            # a first launch on its way out to i^1 is the rotation's too: the pattern may
            # have its first sortie end at its first pass (its STOP brings it home from
            # there, and a charged airframe flies the ID's first full sortie from the next),
            # as the advisor flies it; judged only from its first pass, the pattern's
            # first departures came a pass late, off their slots, and cost a spare a sortie
            # of one round each (the soak's drones 5 and 10)
            # ... and so is every later one (a relaunch, a swap, a replacement): a replacement
            # for a drone lost after its first pass joined at its slot's pass unseen, flew on
            # to an energy landing at its neighbour's slot, and their vertices waited 1.7
            # rounds (the soak's drone 16)
            first = q.phases.arrival(d, now)
            flying = a.state is AgentState.FLYING or (
                first is not None and a.state is AgentState.TAKING_OFF
            )
            if flying and (on_cycle or first is not None) and not af.lost:
                self.left_at.pop(d, None)
                # (passes not reported keep its phase; the leg it flies says which is next)
                nxt = (
                    first if first is not None else q.phases.next_pass(d, now, heading_to=a.leg_to)
                )
                assert nxt is not None
                told = self.told.get(d, (0.0, None))[1] == sysid or a.stop_pending
                dep: float | None = nxt if told else None
                costs = self._costs(sysid, af)
                if not told and a.energy_left is not None and costs is not None:
                    dep = departure_s(  # (on its way out it pays its way, not a round)
                        now_s=now if first is None else nxt, next_pass_s=nxt, round_s=t,
                        left=a.energy_left, round_cost=costs[0], need=costs[1],
                    )  # fmt: skip
                out[d] = Duty(d, t, dep, None, nxt, told)
            elif d in self.left_at:
                out[d] = Duty(d, t, self.left_at[d], self._back(d, now, first))
            elif a.state in (AgentState.RETURNING, AgentState.LANDING) and seen is not None:
                self.left_at[d] = seen.at
                out[d] = Duty(d, t, seen.at, None)
        return out

    def _back(self, drone: int, now: float, arrival: float | None) -> float | None:
        """When an ID away from its cycle flies it again (wall clock): its launch's arrival
        at i^1 — scheduled, under way, or on its way out — or None when no airframe has been
        timed for it yet. (A launch leaving its queue was taken for none until its airframe
        was in the air: the ID's window ran on, and its neighbours were alarmed as away
        together with it at every swap of the 8-hour soak.)"""
        due = self.queue.due(drone)
        if due is not None:
            return due + self._access_wall(drone)
        if arrival is not None:
            return arrival
        if drone in self.queue.launching:  # (sent, not yet flying: it leaves about now)
            return now + self._access_wall(drone)
        return None

    def _costs(self, sysid: int, af: Airframe) -> tuple[float, float] | None:
        """What a round costs the airframe and what another round needs (battery fractions).
        Until its agent has flown a round of this flight it has only a prior, which prices level
        flight at the climb's rate: a 4-round sortie forecast as 2, and the pattern then took
        the spare home after one round (the 8-hour soak's airframes landed with 78 % left). So
        the figures the agent measured on the airframe's last flight stand in for its prior
        (kept in the database across a restart of the OCU); for an airframe never flown, the
        airframe profile's (``[mission.airframe]``, as the advisor flies it) — unless even the
        prior forecasts more rounds: its fractions are of the profile's battery, and an
        airframe whose pessimistic prior outlasts them carries a bigger one (a 400 Wh airframe
        on an 80 Wh profile was told home after its first round, with 95 % left). On its way
        out to its first pass its agent has no figures yet (they come with its first decision
        there): the kept or the profile's stand in alone, so that the pattern can end a first
        sortie at that pass."""
        a = af.agent
        mine = None
        if a.energy_round is not None and a.energy_need is not None:
            mine = (float(a.energy_round), float(a.energy_need))
        if not a.rounds:
            kept = self._measured_costs.get(sysid)
            if kept is not None:
                return kept
            drone = self.bindings.drone_of(sysid)
            plan = self.planbook.mission.plan
            if drone is None or not 0 <= drone < plan.drones:
                return mine
            profile = self._profile_costs.get(plan.cell_of(drone)[0].index, mine)
            if profile is None or mine is None:
                return profile
            return max(profile, mine, key=lambda c: _rounds_from(a.energy_left, *c))
        if mine is None:
            return None
        kept = self._measured_costs.get(sysid)
        if kept is None or max(abs(kept[0] - mine[0]), abs(kept[1] - mine[1])) > COSTS_SAVED_AT:
            self._measured_costs[sysid] = mine
            saved = {str(k): list(v) for k, v in self._measured_costs.items()}
            self.db.set_meta(COSTS_META, json.dumps(saved))
        return mine

    def _access_wall(self, drone: int) -> float:
        """A launch's flight from the pad to i^1 (wall seconds), as launches have flown it."""
        mission = self.planbook.mission
        if self._access[0] is not mission:
            self._access = (mission, {x.drone: x.access_s for x in mission.schedule.slots})
        return self.queue.phases.fly_wall(self._access[1][drone])

    def _away(self, duty: Duty, at: float) -> float:
        """How long a departure at ``at`` leaves the ID away: until the first airframe can
        launch to reach i^1 at the drone's phase — one no drone flies (charged now, or once
        its charger has filled it), or its own once landed and charged — at least a round (as
        the advisor flies it: ocu.planning.endurance)."""
        access = self._access_wall(duty.drone)
        charge = self.queue.phases.clock.wall_s(self.planbook.mission.plan.config.airframe.charge_s)
        own = at + access + self._to_charge(duty, at) * charge  # landed, then charged
        ready = min(self._free[0], own) if self._free else own
        m = max(1, math.ceil((ready + access - at) / duty.round_s - ROUNDS_EPS))
        return m * duty.round_s

    def _to_charge(self, duty: Duty, at: float) -> float:
        """The share of its battery the drone's airframe charges after leaving at ``at``: what
        it will have used by then and on its way back, by its agent's figures (a sortie cut
        short to keep the pattern lands with most of its battery, and is charged again within
        the round: the advisor flies it so). Unknown figures: all of it above the reserve."""
        full = 1.0 - EnergyPolicy().reserve
        af = self.queue.drones.airframe(duty.drone)
        if af is None or duty.next_pass_s is None:
            return full
        a = af.agent
        costs = self._costs(af.sysid, af)
        if a.energy_left is None or costs is None:
            return full
        now = self.queue.clock()
        share = min(max((duty.next_pass_s - now) / duty.round_s, 0.0), 1.0)
        rounds = max(0.0, (at - duty.next_pass_s) / duty.round_s)
        have = a.energy_left - costs[0] * (share + rounds)
        back = 0.0 if a.energy_back is None else a.energy_back / 2.0  # (the figure is 2x)
        return min(max(CHARGED_PCT / 100.0 - (have - back), 0.0), full)

    def _pool_ready(self, now: float) -> list[float]:
        """When each airframe no drone flies holds a charged battery (wall clock), soonest
        first: charged ones now, those on a charger once it has filled them."""
        charge = self.queue.phases.clock.wall_s(self.planbook.mission.plan.config.airframe.charge_s)
        out = []
        for _sysid, af in self._spares(charged=False):
            pct = af.battery_pct or 0
            out.append(now + max(CHARGED_PCT - pct, 0) / 100.0 * charge)
        return sorted(out)

    def stagger(self, now: float) -> None:
        duties = self.duties(now)
        plan = self.planbook.mission.plan
        self._free = self._pool_ready(now)
        by_cell: dict[int, dict[int, Duty]] = {}
        alone: list[Alone] = []
        longest = self._shortest_sortie(now)
        for d, x in duties.items():
            by_cell.setdefault(plan.cell_of(d)[0].index, {})[d] = x
        rate = self.queue.phases.clock.rate
        for cell in plan.cells:
            mine = by_cell.get(cell.index)
            if not mine:
                continue
            judge = self._wall_judge(cell.index, rate)

            def ring(d: int, c: Any = cell) -> tuple[int, int]:
                return neighbours(c.first_drone, c.k, d)

            rota = self._rota(cell.index, longest)
            retire, fc = rotation(mine, ring, away_s=self._away, clashes=judge, rota=rota)
            for d in retire:
                self._retire(d, mine[d], now)
            self.forecast.update(fc)
            cell_pairs = [
                (cell.first_drone + i, cell.first_drone + (i + 1) % cell.k) for i in range(cell.k)
            ]
            alone += unvisited(fc, cell_pairs, judge)
        # a drone that has not flown a round yet this flight forecasts its departure from its
        # agent's prior (climb-rate energy for level flight: pessimistic), which its first
        # measured round replaces; alarms wait for that (the forecast itself is served)
        prior = {
            d for d, x in duties.items() if x.next_pass_s is not None and not self._measured(d)
        }
        self._say_alone([a for a in alone if not prior & set(a.drones)], now)

    def _wall_judge(self, cell: int, rate: float) -> SharedPasses:
        """The cell's shared passes on the wall clock the duties are planned on: the plan's
        are mission seconds. (Judged in mission seconds, the windows of a swarm at x6 were
        off by six: the stagger let neighbours leave together and kept others apart for
        nothing — the service's phase-in was not the advisor's.) Made again when the
        vehicles' rate has moved by more than a percent."""
        got = self._wall_judges.get(cell)
        if got is not None and abs(got[0] - rate) <= 0.01 * rate:
            return got[1]
        mine = self._judges[cell]
        scaled = SharedPasses(
            mine.round_s / rate,
            {k: [(x / rate, y / rate) for x, y in v] for k, v in mine.offsets.items()},
        )
        self._wall_judges[cell] = (rate, scaled)
        return scaled

    def _measured(self, drone: int) -> bool:
        """Has the drone's agent measured a round of this flight (its E_ROUND is no prior)?"""
        af = self.queue.drones.airframe(drone)
        return af is not None and (af.agent.rounds or 0) >= 1

    def _say_alone(self, alone: list[Alone], now: float) -> None:
        """One alarm for the pairs newly forecast away together (each said again at most
        every ten rounds)."""
        quiet = 10 * self._round_wall(0) if self.planbook.mission.plan.drones else 0.0
        new = [a for a in alone if now - self._alone_said.get(a.drones, -math.inf) >= quiet]
        if not new:
            return
        for a in new:
            self._alone_said[a.drones] = now
        first = min(new, key=lambda a: a.from_s)
        pairs = ", ".join(f"{a}-{b}" for a, b in (x.drones for x in new[:12]))
        more = f" and {len(new) - 12} more" if len(new) > 12 else ""
        self.events.emit(
            "alarm", "coverage_forecast",
            f"coverage forecast: {len(new)} pair(s) of neighbours will be away together (drones "
            f"{pairs}{more}; the first{self._in(first.from_s, now)}), so the vertices they share "
            "will wait more than a round: not enough charged airframes take over in time and "
            "no earlier landing keeps them apart (add spares or chargers: ocu plan --advise)",
            drone=first.drones[0], data={"pairs": [list(x.drones) for x in new]},
        )  # fmt: skip

    def _rota(self, cell: int, longest: int) -> tuple[Pattern, IndexFn] | None:
        """The cell's rotation pattern for ``longest``, the shortest sortie its airframes fly
        (:meth:`_shortest_sortie`)."""
        key = (cell, longest)
        if key not in self._patterns:
            m = self.planbook.mission
            judge = self._judges.get(cell)
            self._patterns[key] = cell_pattern(m.plan, m.schedule, cell, longest, judge)
        got = self._patterns[key]
        return None if got is None else (got, self.queue.phases.index_at)

    def _shortest_sortie(self, now: float) -> int:
        """Rounds the weakest airframe flies from a full battery (:meth:`_weakest`), held: a
        new figure is taken once it has stood for PERIOD_HOLD_ROUNDS rounds. Each change of it
        changes every cell's pattern, and with it every drone's slot: the 8-hour soak's dipped
        to 1 for moments (period 2 for 4), and spares that had just taken over were told home
        after one round with 78 % left."""
        got = self._weakest()
        held = self._period
        if held is None:  # (a new plan: the first reading; kept across restarts)
            self._hold_period(held := (got, now))
        if got == held[0]:
            self._period_next = None
            return got
        if self._period_next is None or self._period_next[0] != got:
            self._period_next = (got, now)
        hold = PERIOD_HOLD_ROUNDS * (
            self._round_wall(0) if self.planbook.mission.plan.drones else 0.0
        )
        if now - self._period_next[1] >= hold:
            self._hold_period(held := (got, now))
            self._period_next = None
        return held[0]

    def _weakest(self) -> int:
        """Rounds the weakest airframe (not refused) flies from a full battery, from the round
        its agent measured in flight (the profile's forecast until one has)."""
        rounds = []
        for sysid, af in list(self.fleet.airframes.items()) if self.fleet is not None else []:
            a = af.agent
            if sysid in self.unfit or a.energy_round is None or a.energy_need is None:
                continue
            if not a.rounds:  # before its first round its agent has only a prior (pessimistic)
                continue
            if a.state is not AgentState.FLYING:  # (landed, launching: last flight's figures)
                continue
            if a.energy_round <= 0.0 or not math.isfinite(a.energy_round):
                continue
            back = 0.0 if a.energy_back is None else a.energy_back / 2.0
            have = 1.0 - back  # launched full: the way out costs about half the way back
            if have >= a.energy_need:  # (one that cannot fly a round is refused, not counted)
                rounds.append(math.floor((have - a.energy_need) / a.energy_round) + 1)
        if not rounds:
            return self._profile_rounds
        return max(1, min(rounds))

    def _in(self, at: float, now: float) -> str:
        ahead = self.queue.mission_s(at - now)
        return " now" if ahead <= 0.0 else f" in {ahead:.0f} s"

    def _retire(self, drone: int, duty: Duty, now: float) -> None:
        self.told[drone] = (now, self.bindings.sysid_of(drone))
        assert duty.next_pass_s is not None
        rounds = (
            0
            if duty.depart_s is None
            else max(0, round((duty.depart_s - duty.next_pass_s) / duty.round_s))
        )
        why = (
            f", {rounds} round(s) before its battery would, so that it and its neighbours are "
            "not away together"
            if rounds
            else ", where its battery is forecast to bring it home: the pass of its rotation "
            "slot (told, in case it holds more than forecast)"
        )
        self.events.emit(
            "info", "stagger",
            f"drone {drone} lands at its next pass home{self._in(duty.next_pass_s, now)}{why}",
            drone=drone,
        )  # fmt: skip
        if self.agents is not None:
            self._pool.submit(self._stop_one, drone)

    def _stop_one(self, drone: int) -> None:
        assert self.agents is not None
        try:
            self.agents.command(drone, "stop", STOP)
        except OcuError as exc:
            self.told.pop(drone, None)  # asked again at the next stagger
            log.info("stagger STOP of drone %d: %s", drone, exc)

    def json(self, now: float) -> dict[str, Any]:
        """Per drone: its planned departure and return; per airframe refused, why."""
        scale = self.queue.phases.clock.rate  # (mission seconds, as the vehicles fly)
        drones = []
        for d, duty in sorted(self.forecast.items()):
            drones.append({
                "drone": d,
                "next_pass_in_s": None if duty.next_pass_s is None
                else round((duty.next_pass_s - now) * scale, 1),
                "departs_in_s": None if duty.depart_s is None or math.isinf(duty.depart_s)
                else round((duty.depart_s - now) * scale, 1),
                "back_in_s": None if duty.back_s is None or math.isinf(duty.back_s)
                else round((duty.back_s - now) * scale, 1),
                "told": duty.told,
            })  # fmt: skip
        return {
            "drones": drones,
            "unfit": {str(s): v for s, v in self.unfit.items()},
            "charging": sorted(self.charging),
        }
