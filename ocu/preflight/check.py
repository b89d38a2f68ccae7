"""The preflight check of each airframe: read its failsafe parameters, compare them with the
mission's safe profile (:mod:`ocu.preflight.profile`), and set them or refuse the launch.

An airframe is checked when it appears and again each time it reappears after being lost (an
autopilot that rebooted may hold other parameters), and a launch never starts without a verdict
of this appearance: ``passed`` (every rule held), ``corrected`` (``correct`` mode set what
differed and a fresh read of each gave its value back) or else it is refused, saying each difference
(``refused``; ``unanswered`` when the autopilot answered no parameter read). A check some
parameters of which went unanswered (a busy link, an autopilot still booting) is made again
after ``RETRY_S``, so a lost packet never refuses an airframe for good. ArduCopter sends
PARAM_VALUE to every link when anyone changes a parameter: a change to a profile parameter
after the check makes the verdict stale, and the airframe is checked again before its next
launch. Checks run on their own few threads, so a thousand airframes appearing at once do not
hold up launches or commands. The same threads measure the failsafe path the profile chooses,
landing in place, against the plan (:mod:`ocu.safety.descent`), and say before any launch when
it is not clear of the other drones' legs from everywhere on the route.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ocu.bus import PlanChanged
from ocu.errors import OcuError, PreflightRefused
from ocu.fleet.fleet import Fleet
from ocu.link.endpoint import Message
from ocu.link.hub import LinkHub
from ocu.planning.plan import Plan
from ocu.preflight.params import AUTOPILOT, param_name, read_params, same, write_params
from ocu.preflight.profile import Rule, safe_profile
from ocu.safety.descent import DescentReport, descent_clearance
from ocu.service.events import EventLog

log = logging.getLogger("ocu.preflight")

Mode = Literal["correct", "refuse"]
State = Literal["checking", "passed", "corrected", "refused", "unanswered", "stale"]
PARALLEL = 8  #: airframes checked at once (each mostly waits for its autopilot)
RETRY_S = 10.0  #: wall seconds before a check with parameters unanswered is made again
ARDUPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA


@dataclass
class Verdict:
    """The outcome of one airframe's check."""

    sysid: int
    state: State
    at: float
    values: dict[str, float] = field(default_factory=dict)  #: every profile parameter read
    differences: list[dict[str, Any]] = field(default_factory=list)  #: rules that do not hold
    changed: list[dict[str, Any]] = field(default_factory=list)  #: what correct mode set

    @property
    def unsure(self) -> bool:
        """Not every parameter was answered (a busy link, a booting autopilot): asked again."""
        return self.state == "unanswered" or any(d["value"] is None for d in self.differences)

    @property
    def may_launch(self) -> bool:
        return self.state in ("passed", "corrected")

    def reason(self) -> str:
        """The differences, one line: what the operator must change."""
        if self.state == "unanswered":
            return f"airframe {self.sysid} answered no parameter read: its preflight failed"
        parts = [
            f"{d['name']} = {_show(d['value'])} (wants {d['wants']}: {d['why']})"
            for d in self.differences
        ]
        return f"airframe {self.sysid} fails its preflight: " + "; ".join(parts)

    def note(self) -> str:
        """One line for the page: what was set, or what fails (the reasons: /api/preflight)."""
        if self.state == "corrected":
            return "set " + ", ".join(
                f"{c['name']} {c['from']:g} → {c['to']:g}" for c in self.changed
            )
        if self.state in ("refused", "unanswered"):
            return (
                "; ".join(
                    f"{d['name']} = {_show(d['value'])} (wants {d['wants']})"
                    for d in self.differences
                )
                or "no parameter read was answered"
            )
        return ""

    def json(self) -> dict[str, Any]:
        return {
            "state": self.state, "at": self.at, "differences": self.differences,
            "changed": self.changed, "values": self.values,
        }  # fmt: skip


def _show(value: float | None) -> str:
    return "absent" if value is None else f"{value:g}"


class Preflight:
    """Every airframe's verdict; ``tick`` starts the checks due, ``require`` gates a launch."""

    def __init__(
        self, *, hub: LinkHub, fleet: Fleet, events: EventLog, rules: list[Rule], mode: Mode,
        plan: Plan, clock: Callable[[], float] = time.time, retry_s: float = RETRY_S,
    ) -> None:  # fmt: skip
        self.hub, self.fleet, self.events = hub, fleet, events
        self.rules, self.mode, self.clock = rules, mode, clock
        self.retry_s = retry_s  #: a verdict with parameters unanswered is checked again after
        self._by_name = {r.name: r for r in rules}
        self.verdicts: dict[int, Verdict] = {}
        self._running: dict[int, Future[Verdict]] = {}
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=PARALLEL, thread_name_prefix="ocu-preflight")
        self._plan = plan
        self._closed = False
        #: landing in place from the plan's legs (ocu.safety.descent); None while measured
        self.descent: DescentReport | None = None
        self._measure_soon(plan, said=False)

    def on_plan(self, event: PlanChanged) -> None:
        """Any plan: its landing-in-place paths are measured again; a new plan also brings its
        profile (speeds, altitudes, mode), and every verdict is judged again."""
        self._measure_soon(event.mission.plan, said=event.cause == "edit")
        if event.cause != "new":
            return
        config = event.mission.plan.config
        with self._lock:
            self.rules, self.mode = safe_profile(config), config.preflight
            self._by_name = {r.name: r for r in self.rules}
            for v in self.verdicts.values():
                v.state = "stale"
                self._publish(v)

    def _measure_soon(self, plan: Plan, *, said: bool) -> None:
        """Measure ``plan``'s descents on the pool (12 s for 1000 drones here); an unsafe
        result is said once per new plan (``said``: not again for each edit)."""
        with self._lock:
            self._plan, self.descent = plan, None
        self._pool.submit(self._measure, plan, said)

    def _measure(self, plan: Plan, said: bool) -> None:
        if self._plan is not plan:
            return  # edited again before its turn: only the newest plan is measured
        try:
            report = descent_clearance(plan)
        except Exception:
            log.exception("measuring the landing-in-place paths")
            return
        with self._lock:
            if self._plan is not plan:
                return  # a newer plan is being measured
            self.descent = report
        if not report.safe and not said:
            self.events.emit("warning", "landing_in_place", report.words(plan.legs)
                             + " (the failsafe action for a critical battery, no position "
                             "estimate, GPS loss and a fence breach)")  # fmt: skip

    def close(self) -> None:
        self._closed = True
        self._pool.shutdown(wait=False, cancel_futures=True)

    # -- when to check -----------------------------------------------------------------------
    def tick(self) -> None:
        """Check every airframe that has no verdict of its current appearance."""
        for af in list(self.fleet.airframes.values()):
            with self._lock:
                v = self.verdicts.get(af.sysid)
                if af.lost:
                    if v is not None and v.state != "stale":
                        v.state = "stale"  # its next appearance is checked afresh
                        self._publish(v)
                    continue
                due = (
                    v is None
                    or v.state == "stale"
                    or (v.unsure and self.clock() - v.at >= self.retry_s)
                )
                if due and af.sysid not in self._running and len(self._running) < PARALLEL:
                    self._start(af.sysid)

    def on_message(self, msg: Message, airframe: int) -> None:
        """Hub listener: a profile parameter changed after the check makes it stale."""
        if msg.get_type() != "PARAM_VALUE" or msg.get_srcComponent() != AUTOPILOT:
            return
        name = param_name(msg.param_id)
        with self._lock:
            v = self.verdicts.get(airframe)
            if v is None or airframe in self._running or name not in v.values:
                return
            if same(v.values[name], float(msg.param_value)) or v.state == "stale":
                return
            v.state = "stale"
            self._publish(v)
        self.events.emit(
            "warning", "preflight_stale",
            f"airframe {airframe}: {name} changed to {float(msg.param_value):g} after its "
            "preflight; it is checked again before it launches",
            sysid=airframe,
        )  # fmt: skip

    def require(self, sysid: int) -> Verdict:
        """A verdict of this appearance that lets the airframe launch (checked now if there is
        none); raises PreflightRefused with the differences otherwise."""
        with self._lock:
            v = self.verdicts.get(sysid)
            running = self._running.get(sysid)
            if running is None and (v is None or v.state == "stale" or v.unsure):
                running = self._start(sysid)  # (unsure: a launch asks once more, now)
        if running is not None:
            v = running.result()
        assert v is not None
        if not v.may_launch:
            raise PreflightRefused(v.reason())
        return v

    def pending(self, sysid: int) -> bool:
        """No sure verdict of this appearance yet (a launch waits for it, while parameters
        that went unanswered are asked again)."""
        with self._lock:
            v = self.verdicts.get(sysid)
            return sysid in self._running or v is None or v.state == "stale" or v.unsure

    def recheck(self, sysid: int) -> None:
        with self._lock:
            if sysid not in self._running:
                self._start(sysid)

    def _start(self, sysid: int) -> Future[Verdict]:
        """(lock held)"""
        fut = self._pool.submit(self._check, sysid)
        self._running[sysid] = fut
        return fut

    # -- the check ---------------------------------------------------------------------------
    def _check(self, sysid: int) -> Verdict:
        try:
            v = self._judge(sysid)
        except Exception as exc:
            if not isinstance(exc, OcuError):
                log.exception("preflight of airframe %d", sysid)
            v = Verdict(sysid, "unanswered", self.clock())
            v.differences = [{"name": "-", "value": None, "wants": "-", "why": str(exc)}]
        with self._lock:
            self.verdicts[sysid] = v
            self._running.pop(sysid, None)
            self._publish(v)
        self._say(v)
        if not self._closed:  # the next airframe due starts now, not at the watch's next turn
            with contextlib.suppress(RuntimeError):  # (the pool shut down just now)
                self.tick()
        return v

    def _judge(self, sysid: int) -> Verdict:
        with self._lock:
            self._publish(Verdict(sysid, "checking", self.clock()))
        af = self.fleet.get(sysid)
        if af is not None and af.autopilot not in (ARDUPILOT, None):
            v = Verdict(sysid, "refused", self.clock())
            v.differences = [{
                "name": "autopilot", "value": float(af.autopilot), "wants": f"{ARDUPILOT:g}",
                "why": "the safe profile is written for ArduCopter's parameters only",
            }]  # fmt: skip
            return v
        got = read_params(self.hub, sysid, self._by_name)
        if not got:
            return Verdict(sysid, "unanswered", self.clock())
        values = {n: val for n, (val, _) in got.items()}
        changed: list[dict[str, Any]] = []
        if self.mode == "correct":
            fixes = {
                r.name: (r.fix, got[r.name][1])
                for r in self._failing(values) if r.fix is not None and r.name in got
            }  # fmt: skip
            for name, back in write_params(self.hub, sysid, fixes).items() if fixes else ():
                changed.append({"name": name, "from": values[name], "to": back})
                values[name] = back
        failing = self._failing(values)
        state: State = "refused" if failing else ("corrected" if changed else "passed")
        v = Verdict(sysid, state, self.clock(), values=values, changed=changed)
        v.differences = [
            {"name": r.name, "value": values.get(r.name), "wants": r.wants(), "why": r.why,
             "fix": r.fix}
            for r in failing
        ]  # fmt: skip
        return v

    def _failing(self, values: dict[str, float]) -> list[Rule]:
        return [
            r for r in self.rules
            if r.judged and (r.name not in values or not r.holds(values[r.name]))
        ]  # fmt: skip

    def _publish(self, v: Verdict) -> None:
        """(lock held) The verdict on the airframe, where the drones document shows it."""
        af = self.fleet.get(v.sysid)
        if af is not None:  # short: the drones document carries it for every airframe, twice
            af.preflight = {"state": v.state, "note": v.note()}

    def _say(self, v: Verdict) -> None:
        if v.state == "corrected":
            what = ", ".join(f"{c['name']} {c['from']:g} -> {c['to']:g}" for c in v.changed)
            self.events.emit(
                "info",
                "preflight_corrected",
                f"airframe {v.sysid}: preflight set {what}",
                sysid=v.sysid,
            )
        elif v.state in ("refused", "unanswered"):
            self.events.emit("alarm", "preflight_refused", v.reason(), sysid=v.sysid)

    def json(self) -> dict[str, Any]:
        with self._lock:
            verdicts = {str(s): v.json() for s, v in sorted(self.verdicts.items())}
            plan, descent = self._plan, self.descent
        return {
            "mode": self.mode, "rules": [r.json() for r in self.rules],
            "descent": descent.json(plan.legs) if descent is not None else None,
            "airframes": verdicts,
        }  # fmt: skip
