"""The campaign on Ray: every run an attempt in a Ray task, retried once, never dropped.

Embedded by default: ``ray.init`` starts a local Ray on this machine (all its cores, or
``workers``), bound to 127.0.0.1, and ends it with the campaign. Given an ``address`` (``ray
start``'s, or ``auto``) the campaign joins that cluster instead and leaves it running. Ray's
usage statistics are off (nothing leaves the machine).

The driver keeps as many attempts in flight as the cluster has CPUs for (``cpus_per_run``
each), so "running" is what runs; a retry goes ahead of runs not yet started. An attempt that
produced no report (killed, crashed, timed out, its worker or node lost) is flown once more
(``retries``) in a fresh directory, and then reported failed with every reason. Each attempt's
outcome is appended to ``attempts.jsonl`` as it ends, so even a campaign killed itself leaves
the record of what it flew.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import math
import os
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ocu.campaign.attempt import TERM_GRACE_S, Attempt, Outcome, fly
from ocu.campaign.spec import Campaign
from ocu.errors import ConfigError

log = logging.getLogger("ocu.campaign")
PROGRESS_EVERY_S = 30.0  #: a progress line at least this often while nothing changes
DRIVER_GRACE_S = TERM_GRACE_S + 60.0  #: past an attempt's own timeout, the driver cancels it


@dataclass
class Progress:
    """Runs done / running / failed, and the time left at the rate so far."""

    total: int
    started: float = field(default_factory=time.monotonic)
    done: int = 0  #: runs with a sample
    failed: int = 0  #: runs with none after every attempt
    running: int = 0
    retried: int = 0

    def eta_s(self, now: float | None = None) -> float | None:
        ended = self.done + self.failed
        if not ended:
            return None
        elapsed = (time.monotonic() if now is None else now) - self.started
        return elapsed / ended * (self.total - ended)

    def line(self, now: float | None = None) -> str:
        eta = self.eta_s(now)
        left = "ETA after the first run" if eta is None else f"ETA {_duration(eta)}"
        if self.done + self.failed == self.total:
            took = (time.monotonic() if now is None else now) - self.started
            left = f"took {_duration(took)}"
        return (
            f"runs: {self.done}/{self.total} done, {self.running} running, {self.failed} failed"
            f" ({self.retried} retried); {left}"
        )


def _duration(s: float) -> str:
    s = max(0.0, s)
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"


@dataclass
class Results:
    """Every attempt, and each run's last."""

    attempts: list[Outcome] = field(default_factory=list)
    final: dict[int, Outcome] = field(default_factory=dict)
    wall_s: float = 0.0
    workers: int = 0  #: runs in flight at once
    engine: str = ""


def _loopback(address: str) -> bool:
    host = address.split("://")[-1].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def import_ray(address: str | None) -> Any:
    """The ``ray`` module, imported with the switches this campaign needs: Ray reads them at
    import, so every use of Ray here goes through this."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None or _loopback(address):
        # Ray's node address becomes 127.0.0.1 and it binds nothing else
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    return ray


def _answers(address: str) -> None:
    """Ray retries an address that does not answer for minutes, deaf to signals: ask first."""
    if address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not port.isdigit():
        raise ConfigError(f"--address is HOST:PORT (ray start's) or 'auto', got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5.0).close()
    except OSError as exc:
        raise ConfigError(
            f"no Ray cluster answers at {address} ({exc}): start one with `ray start --head`, "
            "or leave --address out to run on this machine"
        ) from None


@contextmanager
def ray_session(address: str | None, workers: int | None) -> Iterator[str]:
    """Ray, embedded or joined; yields what it is, for the report."""
    if address is not None:
        _answers(address)
    ray = import_ray(address)

    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if address is None:
            cpus = workers or os.cpu_count() or 1
            # "local": a Ray of our own, even when `ray start` runs a cluster on this machine
            ray.init(address="local", num_cpus=cpus, include_dashboard=False, **quiet)
            what = f"local Ray {ray.__version__} (embedded, {cpus} CPUs)"
        else:
            ray.init(address=address, **quiet)
            cpus = int(ray.cluster_resources().get("CPU", 0))
            nodes = len([n for n in ray.nodes() if n.get("Alive")])
            what = f"Ray {ray.__version__} cluster at {address} ({nodes} nodes, {cpus} CPUs)"
    except ConnectionError as exc:
        raise ConfigError(
            f"no Ray cluster answers at {address}: {exc} (start one with `ray start --head`, "
            "or leave --address out to run on this machine)"
        ) from None
    try:
        yield what
    finally:
        ray.shutdown()


def capacity(cpus_per_run: float) -> int:
    """Runs the cluster can hold at once."""
    import ray

    cpus = float(ray.cluster_resources().get("CPU", 0.0))
    held = math.floor(cpus / cpus_per_run + 1e-9)
    if held < 1:
        raise ConfigError(
            f"the Ray cluster has {cpus:g} CPUs, fewer than one run's cpus_per_run "
            f"{cpus_per_run:g}: lower cpus_per_run or add a node"
        )
    return held


def fly_campaign(
    campaign: Campaign,
    workdir: Path,
    *,
    address: str | None = None,
    workers: int | None = None,
    said: Callable[[str], None] = log.info,
) -> Results:
    """Fly every run of ``campaign`` on Ray, writing under ``workdir``."""
    ray = import_ray(address)

    workdir.mkdir(parents=True, exist_ok=True)
    journal = (workdir / "attempts.jsonl").open("a", encoding="utf-8")
    results = Results()
    with ray_session(address, workers) as what, journal:
        results.engine = what
        in_flight = capacity(campaign.cpus_per_run)
        results.workers = min(in_flight, campaign.runs)
        said(f"{what}: {results.workers} runs at once, {campaign.runs} runs")
        task = ray.remote(num_cpus=campaign.cpus_per_run, max_retries=0)(fly)
        waiting = [_attempt(campaign, workdir, i, 1) for i in range(campaign.runs)]
        pending: dict[Any, tuple[Attempt, float]] = {}
        progress = Progress(total=campaign.runs)
        last_said, changed = 0.0, True
        while waiting or pending:
            while waiting and len(pending) < in_flight:
                a = waiting.pop(0)
                pending[task.remote(a)] = (a, time.monotonic())
            progress.running = len(pending)
            if changed or time.monotonic() - last_said >= PROGRESS_EVERY_S:
                said(progress.line())
                last_said, changed = time.monotonic(), False
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            ended: list[Outcome] = [_outcome(ref, *pending.pop(ref)) for ref in ready]
            for ref, (a, since) in list(pending.items()):
                if time.monotonic() - since > a.timeout_s + DRIVER_GRACE_S:
                    ray.cancel(ref, force=True)  # the worker dies; its soak dies with it
                    del pending[ref]
                    ended.append(_lost(a, since, f"not answered {a.timeout_s:g} s + grace"))
            for out in ended:
                results.attempts.append(out)
                journal.write(json.dumps(out.as_dict()) + "\n")
                journal.flush()
                if out.measured:
                    progress.done += 1
                    results.final[out.run] = out
                elif out.number <= campaign.retries:
                    progress.retried += 1
                    waiting.insert(0, _attempt(campaign, workdir, out.run, out.number + 1))
                    said(f"run {out.run} attempt {out.number} failed ({out.reason}): retrying")
                else:
                    progress.failed += 1
                    results.final[out.run] = out
                    said(f"run {out.run} FAILED after {out.number} attempts: {out.reason}")
            changed = bool(ended)
        progress.running = 0
        said(progress.line())
        results.wall_s = round(time.monotonic() - progress.started, 2)
    return results


def _attempt(campaign: Campaign, workdir: Path, run: int, number: int) -> Attempt:
    wd = workdir / "runs" / f"{run:04d}" / f"attempt-{number}"
    args = campaign.draw(run).soak_args(wd)
    return Attempt(run=run, number=number, args=tuple(args), workdir=str(wd.resolve()),
                   timeout_s=campaign.timeout_s)  # fmt: skip


def _outcome(ref: Any, attempt: Attempt, since: float) -> Outcome:
    import ray

    try:
        out = ray.get(ref)
    except ray.exceptions.RayError as exc:  # the worker or its node died, or it was cancelled
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return _lost(attempt, since, f"its Ray task failed: {type(exc).__name__}: {first}"[:400])
    assert isinstance(out, Outcome)
    return out


def _lost(attempt: Attempt, since: float, reason: str) -> Outcome:
    wall = time.monotonic() - since
    return Outcome(
        run=attempt.run, number=attempt.number, workdir=attempt.workdir, host="?",
        started=time.time() - wall, wall_s=round(wall, 2), exit_code=None, reason=reason,
        sample=None,
    )  # fmt: skip
