"""The soak harness: the whole system faster than real time, with faults, recorded.

It starts ``sitl`` (recording ground truth) with heterogeneous airframes, wind and GPS noise,
one agent process per airframe, and ``ocu serve`` as a child process; launches every drone on
its own at a random instant; then plays the fault plan (:mod:`ocu.soak.faults`) while it
keeps a journal of what it asked for and what the OCU said. Faults:

- ``kill``: the drone's airframe dies in the air; once the OCU reports it lost, the harness
  asks the OCU to replace it with a spare (as an operator would);
- ``link_cut`` / ``link_loss``: the airframe's ground link is cut, or drops 30 % of packets,
  for a while (the drone flies on: its agent is onboard);
- ``ocu_kill``: ``ocu serve`` is killed with SIGKILL, its database checked while it is down,
  and it is restarted; the harness measures how long until the OCU knows every flying drone
  again.

Everything is on 127.0.0.1; every process is started here and ended here, by PID.
"""

from __future__ import annotations

import json
import logging
import random
import secrets
import socket
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from ocu.config import MissionConfig, load_mission
from ocu.demo import DemoStack
from ocu.planning.plan import build_plan
from ocu.planning.schedule import launch_schedule
from ocu.soak.faults import Action, FaultRates, fault_plan
from ocu.soak.service import ServiceProcess

log = logging.getLogger("ocu.soak")
FLYING = {"flying", "returning", "landing", "taking_off", "launching"}


@dataclass(frozen=True)
class SoakOptions:
    mission_path: Path
    workdir: Path
    sim_s: float = 600.0
    speedup: float = 20.0
    spares: int = 1
    seed: int = 1
    rates: FaultRates = field(default_factory=FaultRates)
    battery_wh: tuple[float, float] = (60.0, 110.0)  #: per airframe, uniform in this range
    speed_spread: float = 0.15  #: horizontal/vertical speeds vary by up to +-15 %
    wind_mps: float = 5.0  #: steady wind up to this speed, from a random direction
    gust_mps: float = 1.0
    gps_noise_m: tuple[float, float] = (0.2, 0.8)
    record_every_s: float = 0.2
    signing: bool = True  #: MAVLink 2 signing on every link (a fresh random key per run)


@dataclass
class Journal:
    """What the harness did and saw, for the report."""

    actions: list[dict[str, Any]] = field(default_factory=list)
    losses: list[dict[str, Any]] = field(default_factory=list)  #: airframes killed in the air
    commands: list[dict[str, Any]] = field(default_factory=list)  #: REST commands and outcomes
    restarts: list[dict[str, Any]] = field(default_factory=list)
    events: dict[int, dict[str, Any]] = field(default_factory=dict)  #: every event seen, by id
    missing_events: list[int] = field(default_factory=list)
    changed_events: list[int] = field(default_factory=list)
    unreachable: int = 0  #: REST calls that met a dead OCU (retried)
    wall_s: float = 0.0
    sim_s: float = 0.0


@dataclass
class _Check:
    """A command the OCU accepted, and the effect that must follow by ``deadline``."""

    record: dict[str, Any]
    sysid: int
    deadline: float


class Soak:
    def __init__(self, opts: SoakOptions) -> None:
        self.opts = opts
        self.mission: MissionConfig = load_mission(opts.mission_path)
        self.plan = build_plan(self.mission)
        self.schedule = launch_schedule(self.plan)
        self.round_s = float(self.schedule.round_s.max())
        self.k = self.plan.drones
        self.journal = Journal()
        self.rng = random.Random(opts.seed)
        self.binding = {d: d + 1 for d in range(self.k)}
        self.spares = [self.k + 1 + i for i in range(opts.spares)]
        self.to_replace: list[int] = []
        self.checks: list[_Check] = []
        self.undo: list[tuple[float, dict[str, Any]]] = []  #: (sim time, control command)
        self.cut: set[int] = set()  #: airframes whose ground link is cut right now
        self.carried: dict[int, int] = {}  #: spare sysid -> drone whose pad it was carried to
        self.t0 = 0.0  #: simulated time at which the fault plan starts
        self.stack: DemoStack | None = None
        self.ocu: ServiceProcess | None = None
        self.http = httpx.Client(timeout=5.0)
        self.record_path = opts.workdir / "truth.f8"
        self.plan_json: Any = None

    # ------------------------------------------------------------------------------ set-up
    def vehicle_overrides(self) -> list[dict[str, object]]:
        o, rng = self.opts, self.rng
        out: list[dict[str, object]] = []
        m = self.mission

        def vary(value: float) -> float:
            return round(value * (1.0 + rng.uniform(-o.speed_spread, o.speed_spread)), 3)

        for g in range(self.k + o.spares):
            out.append({
                "speed_h": vary(m.cruise_speed_mps),
                "speed_up": vary(m.climb_speed_mps),
                "speed_dn": vary(m.descent_speed_mps),
                "battery_wh": round(rng.uniform(*o.battery_wh), 1),
                "wind_speed": round(rng.uniform(0.0, o.wind_mps), 2),
                "wind_dir": round(rng.uniform(0.0, 360.0), 1),
                "wind_gust": o.gust_mps,
                "gps_noise_m": round(rng.uniform(*o.gps_noise_m), 2),
                "seed": o.seed * 1000 + g,
            })  # fmt: skip
        return out

    def start(self) -> None:
        o = self.opts
        o.workdir.mkdir(parents=True, exist_ok=True)
        self.record_path.unlink(missing_ok=True)
        self.stack = DemoStack(
            mission=self.mission, workdir=o.workdir, spares=o.spares, speedup=o.speedup,
            per_vehicle=self.vehicle_overrides(),
            signing_key=secrets.token_bytes(32) if o.signing else None,
            sitl_args=[
                "--record", str(self.record_path), "--record-every", str(o.record_every_s),
                "--seed", str(o.seed),
            ],
        ).start()  # fmt: skip
        svc = self.stack.service_overrides()
        config = self.stack.write_service_config(
            o.mission_path, o.workdir / "mission.toml", lost_after_s=3.0
        )
        db = o.workdir / "ocu.sqlite"
        for stale in (db, db.with_name(db.name + "-wal"), db.with_name(db.name + "-shm")):
            stale.unlink(missing_ok=True)
        self.ocu = ServiceProcess(config, db, mavlink=svc["mavlink"])  # type: ignore[arg-type]
        self.ocu.start()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            if len(self.get("/api/drones")["airframes"]) >= self.k + o.spares:
                break
            time.sleep(0.2)
        self.plan_json = self.get("/api/plan")

    def stop(self) -> None:
        if self.ocu is not None:
            self.ocu.stop()
        if self.stack is not None:
            self.stack.stop()
        self.http.close()

    # ------------------------------------------------------------------------------ I/O
    def control(self, **cmd: Any) -> dict[str, Any]:
        assert self.stack is not None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(2.0)
            s.sendto(json.dumps({"id": 1, **cmd}).encode(), ("127.0.0.1", self.stack.control_port))
            reply: dict[str, Any] = json.loads(s.recv(1 << 20))
        return reply

    def sim_time(self) -> float:
        return float(self.control(cmd="ping")["result"]["sim_time"])

    def truth(self, sysid: int) -> dict[str, Any]:
        return dict(self.control(cmd="state", sysid=sysid)["result"])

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
        actions = fault_plan(
            drones=self.k, sim_s=o.sim_s, round_s=self.round_s, rates=o.rates, seed=o.seed
        )
        waiting: list[Action] = list(actions)
        started = time.monotonic()
        last_events = 0.0
        self.t0 = self.sim_time()
        now_sim = 0.0
        while now_sim < o.sim_s:
            now_sim = self.tick()
            while waiting and waiting[0].at_s <= now_sim:
                act = waiting.pop(0)
                retry = self.perform(act, now_sim)
                if retry is not None:
                    waiting.append(retry)
                    waiting.sort(key=lambda a: a.at_s)
            if time.monotonic() - last_events > 1.0 and self.ocu is not None and self.ocu.running:
                last_events = time.monotonic()
                self.poll_events()
                self.replace_lost()
            time.sleep(0.1)
        for _, cmd in self.undo:
            self.restore(cmd)
        self.undo.clear()
        self.poll_events()
        self.finish_checks()
        self.journal.wall_s = time.monotonic() - started
        self.journal.sim_s = now_sim
        assert self.ocu is not None
        self.ocu.stop()
        self.verify_database("final")
        return self.journal

    def tick(self) -> float:
        """Simulated time of the run; undo link faults that are over; settle commands."""
        now_sim = self.sim_time() - self.t0
        while self.undo and self.undo[0][0] <= now_sim:
            self.restore(self.undo.pop(0)[1])
        self.settle_checks()
        return now_sim

    def restore(self, cmd: dict[str, Any]) -> None:
        self.control(**cmd)
        if cmd.get("cut") is False:
            self.cut.discard(int(cmd["sysid"]))

    def perform(self, act: Action, now_sim: float) -> Action | None:
        """Do one action; an action that cannot happen yet comes back, a little later."""
        later = Action(now_sim + 10.0, act.kind, act.drone, act.seconds, act.percent)
        entry = {"sim_s": round(self.t0 + now_sim, 1), **act.as_dict()}  # recording time
        if act.kind == "launch":
            assert act.drone is not None
            r = self.post("/api/commands/launch", {"drones": [act.drone]})
            if r is None:
                return later
            self.command(entry, r, self.binding[act.drone])
        elif act.kind == "kill":
            assert act.drone is not None
            sysid = self.binding[act.drone]
            state = self.truth(sysid)
            if not (state["alive"] and state["airborne"]) or act.drone in self.to_replace:
                if now_sim + 10.0 < self.opts.sim_s - 1.5 * self.round_s:
                    return later  # not flying now (landed to recharge, say): a little later
                self.journal.actions.append({**entry, "skipped": "never found flying in time"})
                return None
            self.control(cmd="kill", sysid=sysid)
            loss = {"sim_s": now_sim + self.t0, "drone": act.drone, "sysid": sysid}
            self.journal.losses.append(loss)
            if self.spares:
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
                (now_sim + act.seconds, {"cmd": "link", "sysid": sysid, "link": "gcs", **restore})
            )
            self.undo.sort(key=lambda u: u[0])
            entry["sysid"] = sysid
        elif act.kind == "ocu_kill":
            self.crash_ocu(act.seconds, entry)
        self.journal.actions.append(entry)
        return None

    def command(self, entry: dict[str, Any], r: httpx.Response, sysid: int) -> None:
        rec = {
            "sim_s": entry["sim_s"], "kind": entry.get("kind", "replace"),
            "drone": entry.get("drone"), "sysid": sysid, "status": r.status_code, "effect": None,
        }  # fmt: skip
        if r.status_code != 200:
            rec["reason"] = r.text[:300]
        self.journal.commands.append(rec)
        if r.status_code == 200:  # the drone must leave the ground within a launch's time
            budget = (120.0 + self.round_s) / self.opts.speedup + 30.0
            self.checks.append(_Check(rec, sysid, time.monotonic() + budget))

    def settle_checks(self) -> None:
        for c in list(self.checks):
            state = self.truth(c.sysid)
            if state["airborne"]:
                c.record["effect"] = "airborne"
                self.checks.remove(c)
            elif not state["alive"]:
                c.record["effect"] = "airframe lost first"
                self.checks.remove(c)
            elif time.monotonic() > c.deadline:
                c.record["effect"] = "lost: never left the ground"
                self.checks.remove(c)

    def finish_checks(self) -> None:
        for c in self.checks:
            c.record["effect"] = "pending at the end of the run"
        self.checks.clear()

    def replace_lost(self) -> None:
        """An operator's move: a drone the OCU reports lost gets a spare airframe, carried first
        to the lost drone's pad (from there its launch flies the certified access legs; the OCU
        refuses a spare whose launch path from elsewhere is not clear)."""
        if not self.to_replace or not self.spares:
            return
        drones = {d["drone"]: d for d in self.get("/api/drones")["drones"]}
        for d in list(self.to_replace):
            af = drones.get(d, {}).get("airframe") or {}
            if not af.get("lost"):
                continue
            spare = self.spares[0]
            if self.carried.get(spare) != d:
                lat, lon, _ = (float(x) for x in self.plan.pads_geodetic()[d])
                self.control(cmd="place", sysid=spare, lat=lat, lon=lon)
                self.carried[spare] = d
                self.journal.actions.append(
                    {"sim_s": round(self.sim_time(), 1), "kind": "carry_spare", "drone": d,
                     "sysid": spare}
                )  # fmt: skip
                continue  # ask once the OCU has heard it at the pad
            r = self.post("/api/commands/replace", {"drone": d, "sysid": spare})
            if r is None:
                return
            entry = {"sim_s": round(self.sim_time(), 1), "kind": "replace", "drone": d}
            self.command(entry, r, spare)
            if r.status_code == 200:
                self.spares.pop(0)
                self.binding[d] = spare
                self.to_replace.remove(d)

    # ------------------------------------------------------------------------------ the OCU dies
    def crash_ocu(self, down_s: float, entry: dict[str, Any]) -> None:
        assert self.ocu is not None
        self.poll_events()
        seen = len(self.journal.events)
        self.ocu.kill()
        killed = time.monotonic()
        integrity = self.verify_database(f"after SIGKILL at {entry['sim_s']} s")
        time.sleep(max(0.0, down_s - (time.monotonic() - killed)))
        spawned = time.monotonic()
        self.ocu.start()
        recovered = self.wait_recovered(spawned, timeout=30.0)
        self.poll_events()
        self.journal.restarts.append({
            "sim_s": entry["sim_s"], "down_wall_s": round(spawned - killed, 2),
            "events_before": seen, "integrity": integrity,
            "recovered_s": None if recovered is None else round(recovered, 2),
        })  # fmt: skip

    def wait_recovered(self, spawned: float, timeout: float) -> float | None:
        """Seconds from the restart until the OCU reports every flying drone as flying, on the
        airframe it is bound to; None if it never does within ``timeout``. A drone whose
        ground link is cut cannot be heard, so it is not waited for."""
        while time.monotonic() - spawned < timeout:
            self.tick()
            try:
                drones = {d["drone"]: d for d in self.get("/api/drones")["drones"]}
            except (httpx.HTTPError, ValueError):
                time.sleep(0.1)
                continue
            ok = True
            for d, sysid in self.binding.items():
                truth = self.truth(sysid)
                if not (truth["alive"] and truth["airborne"]) or sysid in self.cut:
                    continue
                af = drones.get(d, {}).get("airframe") or {}
                state = (af.get("agent") or {}).get("state")
                if af.get("sysid") != sysid or af.get("lost") or state not in FLYING:
                    ok = False
                    break
            if ok:
                return time.monotonic() - spawned
            time.sleep(0.1)
        return None

    # ------------------------------------------------------------------------------ data
    def poll_events(self) -> None:
        """Every event the OCU shows is kept; one it showed before must never change."""
        if self.ocu is None or not self.ocu.running:
            return
        after = 0  # re-read everything: an event lost by a crash would not come back otherwise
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
        self.compare(got)
        self.journal.events.update(got)

    def compare(self, got: dict[int, dict[str, Any]]) -> None:
        for i, old in self.journal.events.items():
            new = got.get(i)
            if new is None:
                if i not in self.journal.missing_events:
                    self.journal.missing_events.append(i)
            elif (new["kind"], new["message"], new.get("drone")) != (
                old["kind"],
                old["message"],
                old.get("drone"),
            ) and i not in self.journal.changed_events:
                self.journal.changed_events.append(i)

    def verify_database(self, when: str) -> str:
        """With the OCU dead: the SQLite file passes its integrity check and holds every event
        the OCU has ever shown (a crash may lose nothing it reported)."""
        assert self.ocu is not None
        try:
            with sqlite3.connect(self.ocu.db, timeout=5.0) as db:
                result = str(db.execute("PRAGMA integrity_check").fetchone()[0])
                rows = db.execute("SELECT id, kind, message, drone FROM events").fetchall()
        except sqlite3.Error as exc:
            return f"{when}: cannot open the database: {exc}"
        stored = {
            int(r[0]): {"id": r[0], "kind": r[1], "message": r[2], "drone": r[3]} for r in rows
        }
        self.compare(stored)
        return result
