"""The soak harness: the whole system faster than real time, with faults, recorded.

It starts ``sitl`` (recording ground truth) with heterogeneous airframes, wind and GPS noise,
one agent process per airframe, and ``ocu serve`` as a child process; launches the swarm on
the plan's staggered schedule (one launch-all, as an operator would; ``launch="random"``:
every drone on its own at a random instant); then plays the fault plan
(:mod:`ocu.soak.faults`) while it keeps a journal (:mod:`ocu.soak.journal`) of what it asked for
and what the OCU said. Recharges are the OCU's own (:mod:`ocu.service.recharge`): spares at the
site take tired drones' IDs, each landed airframe charges for ``airframe.charge_s`` of the
mission file. Which airframe flies which drone is read from the OCU. Faults:

- ``kill``: the drone's airframe dies in the air; once the OCU reports it lost, the harness
  carries a charged spare to the lost drone's pad and asks the OCU to replace it (as an
  operator would);
- ``link_cut`` / ``link_loss``: the airframe's ground link is cut, or drops 30 % of packets,
  for a while (the drone flies on: its agent is onboard);
- ``ocu_kill``: ``ocu serve`` is killed with SIGKILL, its database checked (on a copy) while it
  is down, and it is restarted; the harness measures how long until the OCU knows every flying
  drone again, from the restart and from the moment its API answers.

Everything is on 127.0.0.1; every process is started here and ended here, by PID.
"""

from __future__ import annotations

import logging
import math
import random
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from firmware_rules import AgentState
from ocu.config import MissionConfig, load_mission
from ocu.demo import DemoStack
from ocu.errors import OcuError
from ocu.planning.endurance import SparesAdvice, advise_spares
from ocu.planning.plan import build_plan
from ocu.planning.schedule import launch_schedule
from ocu.safety.launch_path import pad_tolerance_m
from ocu.sitl_control import SitlControl
from ocu.soak.faults import Action, FaultRates, fault_plan
from ocu.soak.journal import Journal, check_database
from ocu.soak.service import ServiceProcess, service_for

log = logging.getLogger("ocu.soak")
#: the agent states (as the API labels them) of a drone that is off the ground
AIRBORNE = frozenset(s.label for s in AgentState if s.airborne)
REPLACE_TRIES = 5  #: refused replacements of one loss before the harness gives up on it
HEARD_STALL_S = 30.0  #: the start-up fails once no new airframe has been heard for this long
HEARD_CAP_S = 600.0  #: ... or after this long in all


def wait_heard(
    count: Callable[[], int], want: int, *,
    clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
) -> str | None:  # fmt: skip
    """Wait until ``count()`` airframes are heard; None once ``want`` are, else what is missing.

    A busy machine brings a hundred agents up slowly: it waits while more are heard and gives
    up once none more has been for HEARD_STALL_S (or after HEARD_CAP_S in all)."""
    start = last_new = clock()
    heard = 0
    while (now := clock()) - last_new < HEARD_STALL_S and now - start < HEARD_CAP_S:
        got = count()
        if got >= want:
            return None
        if got > heard:
            heard, last_new = got, now
        sleep(0.2)
    return (
        f"the OCU heard {heard} of {want} airframes (none more for {HEARD_STALL_S:.0f} s, "
        f"{clock() - start:.0f} s in all)"
    )


@dataclass(frozen=True)
class SoakOptions:
    mission_path: Path
    workdir: Path
    sim_s: float = 600.0
    speedup: float = 20.0
    spares: int = 1
    seed: int = 1
    launch: str = "schedule"  #: "schedule": launch-all on the plan's schedule; "random"
    rates: FaultRates = field(default_factory=FaultRates)
    battery_wh: tuple[float, float] = (60.0, 110.0)  #: per airframe, uniform in this range
    #: horizontal/vertical speed limits up to +15 % above the plan's (the preflight sets the
    #: plan's own: its phases hold only at the plan's speeds)
    speed_spread: float = 0.15
    wind_mps: float = 5.0  #: steady wind up to this speed, from a random direction
    wind_fixed: bool = False  #: every airframe gets exactly ``wind_mps`` (ocu envelope)
    gust_mps: float = 1.0
    gps_noise_m: tuple[float, float] = (0.1, 0.3)  #: 1-sigma per airframe (a 2 m corridor holds it)
    record_every_s: float = 0.2
    signing: bool = True  #: MAVLink 2 signing on every link (a fresh random key per run)
    #: the OCU's recharge rotation (``persistent``): off, nobody is told home early and a
    #: landed drone stays down — the launch schedule's own figure (whole fleet up) is measured
    #: so; on, the pattern's drones land at their slots and the whole fleet is never up at once
    rotation: bool = True


@dataclass
class _Check:
    """A command the OCU accepted, and the effect that must follow by ``deadline_sim``."""

    record: dict[str, Any]
    sysid: int
    deadline_sim: float  #: recording time


class Soak:
    def __init__(self, opts: SoakOptions) -> None:
        self.opts = opts
        self.mission: MissionConfig = load_mission(opts.mission_path)
        self.plan = build_plan(self.mission)
        self.schedule = launch_schedule(self.plan)
        self.round_s = float(self.schedule.round_s.max())
        self.k = self.plan.drones
        self.journal = Journal()
        self.binding = {d: d + 1 for d in range(self.k)}  #: drone -> airframe, as the OCU says
        self.spares = opts.spares  #: spare airframes left for losses
        self.sysids = list(range(1, self.k + opts.spares + 1))
        self.to_replace: list[int] = []
        self.refusals: dict[int, int] = {}  #: drone -> refused replacements so far
        self.checks: list[_Check] = []
        self.undo: list[tuple[float, dict[str, Any]]] = []  #: (run time, control command)
        self.cut: set[int] = set()  #: airframes whose ground link is cut right now
        self.flew: dict[int, int] = {d + 1: d for d in range(self.k)}  #: airframe -> drone
        self.carried: dict[int, int] = {}  #: spare sysid -> drone whose pad it was carried to
        self.t0 = 0.0  #: recording time at which the fault plan starts
        self.stack: DemoStack | None = None
        self.sitl: SitlControl | None = None
        self.ocu: ServiceProcess | None = None
        self.http = httpx.Client(timeout=5.0)
        self.record_path = opts.workdir / "truth.f8"
        self.last_event = 0
        self.airframes: list[dict[str, object]] = []  #: per airframe (sysid g + 1) as flown

    # ------------------------------------------------------------------------------ set-up
    def vehicle_overrides(self, count: int | None = None) -> list[dict[str, object]]:
        """Airframe g's figures (sysid g + 1), drawn in order from the seed: the first
        airframes are the same whatever the count."""
        o, rng = self.opts, random.Random(self.opts.seed)
        out: list[dict[str, object]] = []
        m = self.mission

        def vary(value: float) -> float:
            return round(value * (1.0 + rng.uniform(0.0, o.speed_spread)), 3)

        for g in range(self.k + o.spares if count is None else count):
            wind = o.wind_mps if o.wind_fixed else round(rng.uniform(0.0, o.wind_mps), 2)
            out.append({  # airframe g is sysid g + 1
                "speed_h": vary(m.cruise_speed_mps),
                "speed_up": vary(m.climb_speed_mps),
                "speed_dn": vary(m.descent_speed_mps),
                "battery_wh": round(rng.uniform(*o.battery_wh), 1),
                # the profile's power, as the advisor flies it: level power throughout (also
                # hovering and descending), the climb's while climbing (sitl's defaults drew
                # a fifth less: every soak's airframes were more frugal than those advised for)
                "power_hover_w": m.airframe.power_w,
                "power_cruise_w": m.airframe.power_w,
                "power_climb_w": m.airframe.climb_power_w,
                "wind_speed": wind,
                "wind_dir": round(rng.uniform(0.0, 360.0), 1),
                "wind_gust": o.gust_mps,
                "gps_noise_m": round(rng.uniform(*o.gps_noise_m), 2),
                "seed": o.seed * 1000 + g,
            })  # fmt: skip
        return out

    def advice(self, spares: int | None = None) -> SparesAdvice:
        """The recharge advisor for this run's airframes: every spare count up to the advised
        one (``spares``: that count alone)."""
        top = 2 * self.k if spares is None else spares
        drawn = self.vehicle_overrides(self.k + top)
        batteries = [float(str(a["battery_wh"])) for a in drawn]
        return advise_spares(
            self.plan, batteries_wh=batteries, hours=self.opts.sim_s / 3600.0,
            spares_from=0 if spares is None else spares, spares_max=top,
        )  # fmt: skip

    def start(self) -> None:
        o = self.opts
        o.workdir.mkdir(parents=True, exist_ok=True)
        db = o.workdir / "ocu.sqlite"
        stale = [self.record_path, db, db.with_name(db.name + "-wal")]
        stale += [db.with_name(db.name + "-shm"), *o.workdir.glob("agent_*.flight.jsonl")]
        for path in stale:  # a reused workdir must not mix two runs (agents append their logs)
            path.unlink(missing_ok=True)
        self.airframes = self.vehicle_overrides()
        self.stack = DemoStack(
            mission=self.mission, workdir=o.workdir, spares=o.spares, speedup=o.speedup,
            per_vehicle=self.airframes,
            signing_key=secrets.token_bytes(32) if o.signing else None,
            sitl_args=[
                "--record", str(self.record_path), "--record-every", str(o.record_every_s),
                "--seed", str(o.seed),
            ],
        )  # fmt: skip
        self.stack.start()
        self.sitl = SitlControl(("127.0.0.1", self.stack.control_port))
        self.ocu = service_for(
            self.stack, o.mission_path, db, lost_after_s=3.0, persistent=o.rotation
        )
        self.ocu.start()
        want = self.k + o.spares
        missing = wait_heard(lambda: len(self.get("/api/drones")["airframes"]), want)
        if missing is not None:
            raise OcuError(f"{missing}: see {o.workdir}")

    def stop(self) -> None:
        if self.ocu is not None:
            self.ocu.stop()
        if self.stack is not None:
            self.stack.stop()
        self.http.close()

    # ------------------------------------------------------------------------------ I/O
    def control(self, **cmd: Any) -> Any:
        assert self.sitl is not None
        return self.sitl.call(**cmd)

    def sim_time(self) -> float:
        """Simulated seconds of the recording."""
        assert self.sitl is not None
        return self.sitl.sim_time()

    def truth(self, sysid: int) -> dict[str, Any]:
        assert self.sitl is not None
        return self.sitl.state(sysid)

    def get(self, path: str) -> Any:
        assert self.ocu is not None
        return self.http.get(self.ocu.url + path).json()

    def post(self, path: str, body: dict[str, Any]) -> httpx.Response | None:
        """A changing request; None when the OCU is not there (the caller retries)."""
        assert self.ocu is not None
        if not self.ocu.running:
            return None
        try:
            return self.http.post(
                self.ocu.url + path, json=body, headers=self.ocu.auth(), timeout=20.0
            )
        except httpx.HTTPError:
            self.journal.unreachable += 1
            return None

    # ------------------------------------------------------------------------------ run
    def run(self) -> Journal:
        o = self.opts
        waiting = fault_plan(
            drones=self.k, sim_s=o.sim_s, round_s=self.round_s, rates=o.rates, seed=o.seed
        )
        if o.launch == "schedule":  # one launch-all at once; each drone at its slot
            waiting = [a for a in waiting if a.kind != "launch"]
            waiting.insert(0, Action(0.0, "launch"))
        started = time.monotonic()
        last_poll = 0.0
        self.t0 = self.sim_time()
        now = 0.0
        while now < o.sim_s:
            now = self.tick()
            while waiting and waiting[0].at_s <= now:
                retry = self.perform(waiting.pop(0), now)
                if retry is not None:
                    waiting.append(retry)
                    waiting.sort(key=lambda a: a.at_s)
                now = self.tick()  # an action may take a while (a crashed OCU: seconds)
            if time.monotonic() - last_poll > 1.0 and self.ocu is not None and self.ocu.running:
                last_poll = time.monotonic()
                try:
                    self.poll_events()
                    self.read_bindings()
                    self.replace_lost()
                except (httpx.HTTPError, ValueError, KeyError):
                    self.journal.unreachable += 1  # a busy OCU: next second
            time.sleep(0.1)
        for _, cmd in self.undo:
            self.restore(cmd)
        self.undo.clear()
        self.poll_events(full=True)
        for c in self.checks:
            c.record["effect"] = "pending at the end of the run"
        self.checks.clear()
        self.journal.wall_s = time.monotonic() - started
        self.journal.sim_s = now
        assert self.ocu is not None
        self.ocu.stop()
        self.journal.final_integrity = check_database(self.ocu.db, self.journal)
        return self.journal

    def tick(self) -> float:
        """Run time (simulated seconds since the plan started); undo link faults that are
        over; settle commands whose effect has shown."""
        sim = self.sim_time()
        now = sim - self.t0
        while self.undo and self.undo[0][0] <= now:
            self.restore(self.undo.pop(0)[1])
        self.settle_checks(sim)
        return now

    def restore(self, cmd: dict[str, Any]) -> None:
        self.control(**cmd)
        if cmd.get("cut") is False:
            self.cut.discard(int(cmd["sysid"]))

    def perform(self, act: Action, now: float) -> Action | None:
        """Do one action; an action that cannot happen yet comes back, a little later."""
        later = Action(now + 10.0, act.kind, act.drone, act.seconds, act.percent)
        entry = {"sim_s": round(self.t0 + now, 1), **act.as_dict()}  # recording time
        if act.kind == "launch" and act.drone is None:
            r = self.post("/api/commands/launch", {})
            if r is None:
                return later
            for slot in self.schedule.slots:  # journaled per drone, due at its slot
                one = {**entry, "drone": slot.drone}
                self.command(one, r, self.binding[slot.drone], after_s=slot.launch_s)
                self.journal.actions.append({**one, "at_s": round(now + slot.launch_s, 1)})
            return None
        if act.kind == "launch":
            assert act.drone is not None
            r = self.post("/api/commands/launch", {"drones": [act.drone]})
            if r is None:
                return later
            self.command(entry, r, self.binding[act.drone])
        elif act.kind == "kill":
            assert act.drone is not None
            act = self._flying_instead(act)  # (its drone may be down, changing airframe)
            assert act.drone is not None
            entry["drone"] = act.drone
            sysid = self.binding[act.drone]
            state = self.truth(sysid)
            if not (state["alive"] and state["airborne"]) or act.drone in self.to_replace:
                if now + 10.0 < self.opts.sim_s - 1.5 * self.round_s:
                    return later  # not flying now (landed to recharge, say): a little later
                self.journal.actions.append({**entry, "skipped": "never found flying in time"})
                return None
            self.control(cmd="kill", sysid=sysid)
            at = self.sim_time()
            entry["sim_s"] = round(at, 1)
            self.journal.losses.append({"sim_s": at, "drone": act.drone, "sysid": sysid})
            if self.spares > len(self.to_replace):
                self.to_replace.append(act.drone)
            entry["sysid"] = sysid
        elif act.kind in ("link_cut", "link_loss"):
            assert act.drone is not None
            sysid = self.binding[act.drone]
            fault = {"cut": True} if act.kind == "link_cut" else {"drop": act.percent}
            self.control(cmd="link", sysid=sysid, link="gcs", **fault)
            if act.kind == "link_cut":
                self.cut.add(sysid)
            restore = {"cut": False} if act.kind == "link_cut" else {"drop": 0.0}
            self.undo.append(
                (now + act.seconds, {"cmd": "link", "sysid": sysid, "link": "gcs", **restore})
            )
            self.undo.sort(key=lambda u: u[0])
            entry["sysid"] = sysid
        elif act.kind == "ocu_kill":
            self.crash_ocu(act.seconds, entry)
        self.journal.actions.append(entry)
        return None

    def _flying_instead(self, act: Action) -> Action:
        """A kill aimed at a drone whose airframe is on the ground (landed to change airframe,
        say) goes to the next drone that is in the air: the fault plan kills an airframe in
        flight, whichever ID it flies."""
        assert act.drone is not None
        for i in range(self.k):
            d = (act.drone + i) % self.k
            if d in self.to_replace:
                continue
            state = self.truth(self.binding[d])
            if state["alive"] and state["airborne"]:
                return Action(act.at_s, act.kind, d, act.seconds, act.percent)
        return act

    # ------------------------------------------------------------------------------ commands
    def command(
        self, entry: dict[str, Any], r: httpx.Response, sysid: int, after_s: float = 0.0
    ) -> None:
        rec = {
            "sim_s": entry["sim_s"], "kind": entry.get("kind", "replace"),
            "drone": entry.get("drone"), "sysid": sysid, "status": r.status_code, "effect": None,
        }  # fmt: skip
        if r.status_code != 200:
            rec["reason"] = r.text[:300]
            rec["effect"] = "refused"
        self.journal.commands.append(rec)
        if r.status_code == 200:  # the drone must leave the ground within a launch's time
            deadline = float(entry["sim_s"]) + after_s + 120.0 + self.round_s
            self.checks.append(_Check(rec, sysid, deadline))

    def settle_checks(self, sim: float) -> None:
        for c in list(self.checks):
            state = self.truth(c.sysid)
            if state["airborne"]:
                c.record["effect"] = "airborne"
            elif not state["alive"]:
                c.record["effect"] = "airframe lost first"
            elif sim > c.deadline_sim:
                c.record["effect"] = "lost: never left the ground"
            else:
                continue
            self.checks.remove(c)

    def read_bindings(self) -> None:
        """Which airframe flies which drone, as the OCU says (its rotation swaps them)."""
        view = self.get("/api/drones")
        for x in view["drones"]:
            self.binding[x["drone"]] = int(x["sysid"])
            self.flew[int(x["sysid"])] = x["drone"]

    def _free_spare(self, view: dict[str, Any], d: int) -> int | None:
        """A charged airframe no drone flies (the one already carried to d's pad first)."""
        carried = [s for s, to in self.carried.items() if to == d]
        free = set(view["spares"])
        for s in carried:
            if s in free:
                return s
        ready = [
            a["sysid"]
            for a in view["airframes"]
            if a["sysid"] in free
            and not a["lost"]
            and (a["battery_pct"] or 0) >= 95
            and a["sysid"] not in self.carried
            and a["lat"] is not None
            and not any(self._near_pad(g, a["lat"], a["lon"]) for g in range(self.k) if g != d)
        ]  # fmt: skip  (one the OCU's rotation carried to another drone's pad is kept for it)
        return min(ready) if ready else None

    def replace_lost(self) -> None:
        """An operator's move: a drone the OCU reports lost gets a charged spare airframe,
        carried first to the lost drone's pad (from there its launch flies the certified access
        legs; the OCU refuses a spare whose launch path from elsewhere is not clear). One at a
        time."""
        if not self.to_replace:
            return
        d = self.to_replace[0]
        view = self.get("/api/drones")
        spare_or_none = self._free_spare(view, d)
        if spare_or_none is None:
            return  # none charged yet
        spare = spare_or_none
        drone: dict[str, Any] = next((x for x in view["drones"] if x["drone"] == d), {})
        if not (drone.get("airframe") or {}).get("lost"):
            return  # not yet reported lost
        lat, lon, _ = (float(x) for x in self.plan.pads_geodetic()[d])
        if self.carried.get(spare) != d:
            self.control(cmd="place", sysid=spare, lat=lat, lon=lon)
            self.carried[spare] = d
            sim = round(self.sim_time(), 1)
            self.journal.actions.append(
                {"sim_s": sim, "kind": "carry_spare", "drone": d, "sysid": spare}
            )
            return
        heard: dict[str, Any] = next((a for a in view["airframes"] if a["sysid"] == spare), {})
        if heard.get("lat") is None or not self._near_pad(d, heard["lat"], heard["lon"]):
            return  # ask once the OCU has heard it at the pad
        r = self.post("/api/commands/replace", {"drone": d, "sysid": spare})
        if r is None:
            return
        sim = round(self.sim_time(), 1)
        self.command({"sim_s": sim, "kind": "replace", "drone": d}, r, spare)
        if r.status_code == 200:
            self.spares -= 1
            self.carried.pop(spare, None)
            self.binding[d] = spare
            self.to_replace.pop(0)
            self.journal.replacements.append({"sim_s": sim, "drone": d, "sysid": spare})
        else:
            self.refusals[d] = self.refusals.get(d, 0) + 1
            if self.refusals[d] >= REPLACE_TRIES:
                self.to_replace.pop(0)  # an operator would stop and look: so does the report

    def _near_pad(self, drone: int, lat: float, lon: float) -> bool:
        e, n, _ = self.plan.frame.to_enu(lat, lon, 0.0)
        pad = self.plan.pads[drone]
        return math.hypot(e - pad[0], n - pad[1]) <= pad_tolerance_m(self.plan)

    # ------------------------------------------------------------------------------ the OCU dies
    def crash_ocu(self, down_s: float, entry: dict[str, Any]) -> None:
        assert self.ocu is not None
        self.poll_events(full=True)
        seen = len(self.journal.events)
        self.ocu.kill()
        killed = time.monotonic()
        integrity = check_database(self.ocu.db, self.journal)
        while time.monotonic() - killed < down_s:
            self.tick()  # link faults end on time while the OCU is dead
            time.sleep(0.05)
        spawned = time.monotonic()
        self.ocu.start()
        answering = time.monotonic()
        recovered = self.wait_recovered(timeout=30.0)
        self.poll_events(full=True)
        self.journal.restarts.append({
            "sim_s": entry["sim_s"], "down_wall_s": round(spawned - killed, 2),
            "events_before": seen, "integrity": integrity,
            "api_after_s": round(answering - spawned, 2),
            "recovered_after_api_s": _since(recovered, answering),
            "recovered_after_restart_s": _since(recovered, spawned),
        })  # fmt: skip

    def wait_recovered(self, timeout: float) -> float | None:
        """When (monotonic) the OCU reports every flying drone as flying, on the airframe it is
        bound to; None if not within ``timeout``. A drone whose ground link is cut cannot be
        heard, so it is not waited for."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            self.tick()
            try:
                drones = {d["drone"]: d for d in self.get("/api/drones")["drones"]}
            except (httpx.HTTPError, ValueError):
                time.sleep(0.1)
                continue
            if all(self._known(drones.get(d, {}), sysid) for d, sysid in self.binding.items()):
                return time.monotonic()
            time.sleep(0.1)
        return None

    def _known(self, drone: dict[str, Any], sysid: int) -> bool:
        truth = self.truth(sysid)
        if not (truth["alive"] and truth["airborne"]) or sysid in self.cut:
            return True
        af = drone.get("airframe") or {}
        state = (af.get("agent") or {}).get("state")
        return bool(af.get("sysid") == sysid and not af.get("lost") and state in AIRBORNE)

    # ------------------------------------------------------------------------------ data
    def poll_events(self, *, full: bool = False) -> None:
        """Keep every event the OCU shows. ``full`` re-reads the whole log (after a crash and
        at the end) so an event lost by a crash is missed; otherwise only the new ones."""
        if self.ocu is None or not self.ocu.running:
            return
        after = 0 if full else self.last_event
        got: dict[int, dict[str, Any]] = {}
        try:
            while True:
                page = self.get(f"/api/events?after={after}&limit=5000")
                if not page:
                    break
                for e in page:
                    got[int(e["id"])] = e
                after = int(page[-1]["id"])
        except (httpx.HTTPError, ValueError):
            self.journal.unreachable += 1
            return
        if full:
            self.journal.keep(got)
        else:
            self.journal.compare(got, complete=False)
            self.journal.events.update(got)
        self.last_event = max(self.last_event, after)


def _since(t: float | None, origin: float) -> float | None:
    return None if t is None else round(t - origin, 2)
