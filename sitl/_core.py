"""The swarm engine: sockets, the single-threaded event loop, and the simulation step.

Everything runs on one thread: UDP input is handled as it arrives (so commands are answered
at once), the physics steps on the simulated-time schedule of :class:`~sitl._clock.SimClock`,
telemetry is sent when due on each link, and the mission protocol's retries and timeouts run
on simulated time (as ArduPilot's do in SITL). Other threads talk to the loop only through
:meth:`SwarmCore.call`.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import logging
import queue
import resource
import selectors
import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._clock import SimClock
from sitl._config import VehicleConfig
from sitl._errors import ConfigError, SitlError
from sitl._failsafe import CHECK_HZ as FAILSAFE_HZ
from sitl._fleet import Fleet
from sitl._link import Addr, Channel, Endpoint, split_frames
from sitl._radio import Radio, RadioModel, RadioPlan
from sitl._record import Recorder
from sitl._streams import Streams
from sitl._vehicle import Vehicle

log = logging.getLogger("sitl")
T = TypeVar("T")

LINK_NAMES = ("gcs", "companion", "shared")


@dataclass(frozen=True, slots=True)
class CoreOptions:
    """Resolved options of a swarm (see :class:`sitl.Swarm` for their meaning)."""

    configs: list[VehicleConfig]
    host: str = "127.0.0.1"
    base_port: int = 5760
    speedup: float = 1.0
    outs: list[Addr] = field(default_factory=list)
    shared_gcs_port: int | None = None
    control_port: int | None = None
    seed: int = 0
    step_hz: float = 20.0
    record: str | None = None  #: ground-truth recording file (see :mod:`sitl._record`)
    record_every: float = 0.2  #: simulated seconds between samples
    #: the radios between the vehicles' GCS links and the ground (default: one, loopback-fast)
    radio: RadioPlan = field(default_factory=lambda: RadioPlan(RadioModel()))


def _raise_fd_limit(needed: int) -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft >= needed:
        return
    target = needed if hard == resource.RLIM_INFINITY else min(hard, needed)
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
    if resource.getrlimit(resource.RLIMIT_NOFILE)[0] < needed:
        raise SitlError(f"need {needed} open files but the limit is {soft} (ulimit -n)")


class SwarmCore:
    """Builds every vehicle and endpoint, then runs the loop until :meth:`request_stop`."""

    def __init__(self, opts: CoreOptions) -> None:
        if not opts.configs:
            raise ConfigError("a swarm needs at least one vehicle")
        if not 0 < opts.speedup <= 10_000:
            raise ConfigError(f"speedup must be within (0, 10000], got {opts.speedup}")
        n = len(opts.configs)
        if opts.base_port and opts.base_port + 10 * (n - 1) + 1 > 65535:
            raise ConfigError(f"base port {opts.base_port} leaves no room for {n} vehicles")
        _raise_fd_limit(2 * n + 64)
        self.opts = opts
        self.clock = SimClock(speedup=opts.speedup, dt=1.0 / opts.step_hz)
        self.fleet = Fleet(opts.configs, seed=opts.seed)
        links = 2 * n + (n if opts.shared_gcs_port is not None else 0)
        self.streams = Streams(links, seed=opts.seed)
        self.stream_links: list[tuple[Vehicle, Channel]] = []  # by stream row
        self._uploads: set[Vehicle] = set()  # vehicles receiving a mission upload
        self._fenced: set[Vehicle] = set()  # vehicles whose fence is on (FENCE_ENABLE 1)
        self._failsafe_at = 0.0
        self.vehicles: list[Vehicle] = []
        self.by_sysid: dict[int, list[Vehicle]] = {}
        self.endpoints: list[Endpoint] = []
        self.links: dict[tuple[int, str], Channel] = {}
        self.radios: list[Radio] = []  #: see :mod:`sitl._radio`; vehicle i: radio_of(i)
        self._timers: list[tuple[float, int, Callable[[], None]]] = []
        self._timer_seq = itertools.count()
        self._calls: queue.SimpleQueue[tuple[Callable[[], Any], Future[Any]]] = queue.SimpleQueue()
        #: set by request_stop: a plain flag, as a signal handler may set it while this very
        #: thread is inside a lock (an Event's lock taken twice deadlocked sitl on SIGTERM)
        self._stopping = False
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        self.shared: Endpoint | None = None
        self.control: Endpoint | None = None
        self._probe = mavlink.MAVLink(None)
        self.steps_run = 0
        self.recorder: Recorder | None = None
        try:
            self._build()
            if opts.record is not None:
                self.recorder = Recorder(
                    opts.record, every=opts.record_every, sysids=[v.sysid for v in self.vehicles]
                )
        except BaseException:
            self.close()
            raise

    # -------------------------------------------------------------------------- build
    def _build(self) -> None:
        o = self.opts
        plan = o.radio
        self.radios = [
            Radio(plan.model, name=f"radio {r}", speedup=o.speedup, schedule=self.schedule,
                  seed=o.seed * 1_000_003 + r)
            for r in range(plan.radios(len(o.configs)))
        ]  # fmt: skip
        for i, cfg in enumerate(o.configs):
            v = Vehicle(
                i, cfg, fleet=self.fleet, streams=self.streams, clock=self.clock,
                speedup=o.speedup, on_mission_busy=self._mission_busy, on_fence=self._fence_on,
            )  # fmt: skip
            self.vehicles.append(v)
            self.by_sysid.setdefault(v.sysid, []).append(v)
            for j, name in enumerate(("gcs", "companion")):
                port = o.base_port + 10 * i + j if o.base_port else 0
                ep = self._endpoint(port, f"vehicle {v.sysid} {name} link")
                if name == "gcs":
                    ep.outs = list(o.outs)
                ch = self._channel(v, name, ep, link_id=j)
                if name == "gcs":  # the companion's link is a wire on board, never a radio
                    ch.radio = self.radio_of(i)
                ep.on_datagram = self._direct_handler(ep, ch)
        if o.shared_gcs_port is not None:
            shared_ids = [v.sysid for v in self.vehicles]
            if len(set(shared_ids)) != len(shared_ids):
                raise ConfigError(
                    "the shared GCS port needs a distinct sysid per vehicle (at most 254 vehicles)"
                )
            self.shared = self._endpoint(o.shared_gcs_port, "shared GCS port")
            for v in self.vehicles:
                self._channel(v, "shared", self.shared, link_id=2).radio = self.radio_of(v.i)
            self.shared.on_datagram = self._shared_datagram
        if o.control_port is not None:
            from sitl._control import ControlServer

            self.control = self._endpoint(o.control_port, "control port")
            server = ControlServer(self, self.control)
            self.control.on_datagram = server.on_datagram

    def _endpoint(self, port: int, name: str) -> Endpoint:
        ep = Endpoint(self.opts.host, port, name)
        self.endpoints.append(ep)
        self._sel.register(ep.sock, selectors.EVENT_READ, ep)
        return ep

    def _channel(self, v: Vehicle, name: str, ep: Endpoint, link_id: int) -> Channel:
        ch = Channel(
            name=name, endpoint=ep, sysid=v.sysid, compid=1, link_id=link_id,
            signing_key=v.config.signing_key, schedule=self.schedule,
            seed=v.config.seed * 7 + link_id,
        )  # fmt: skip
        ch.deliver = v.on_message
        ch.stream_row = len(self.stream_links)
        self.stream_links.append((v, ch))
        v.channels.append(ch)
        self.links[(v.i, name)] = ch
        return ch

    def _fence_on(self, v: Vehicle, on: bool) -> None:
        if on:
            self._fenced.add(v)
        else:
            self._fenced.discard(v)

    def _mission_busy(self, v: Vehicle, busy: bool) -> None:
        if busy:
            self._uploads.add(v)
        else:
            self._uploads.discard(v)

    def radio_of(self, i: int) -> Radio:
        """The radio vehicle ``i``'s GCS links are behind."""
        return self.radios[self.opts.radio.radio_of(i)]

    @staticmethod
    def _direct_handler(ep: Endpoint, ch: Channel) -> Callable[[bytes, Addr], None]:
        radio = ch.radio
        if radio is None:

            def handle(data: bytes, addr: Addr) -> None:
                ep.note_peer(addr)
                ch.receive(data)

        else:
            receive = ch.receive

            def handle(data: bytes, addr: Addr) -> None:
                ep.note_peer(addr)
                radio.carry(data, receive)

        return handle

    def _shared_datagram(self, data: bytes, addr: Addr) -> None:
        """Frames for the shared port, routed by target system. On the air a frame is sent
        once per radio, however many of the vehicles behind it it is for (a broadcast)."""
        assert self.shared is not None
        self.shared.note_peer(addr)
        for frame in split_frames(data):
            try:
                msg = self._probe.decode(bytearray(frame))
            except Exception:
                continue
            target = getattr(msg, "target_system", 0)
            vs = self.by_sysid.get(target, []) if target > 0 else self.vehicles
            by_radio: dict[int, list[Channel]] = {}
            for v in vs:
                ch = self.links[(v.i, "shared")]
                assert ch.radio is not None
                by_radio.setdefault(id(ch.radio), []).append(ch)
            for chans in by_radio.values():

                def arrive(f: bytes, chans: list[Channel] = chans) -> None:
                    for ch in chans:
                        ch.receive(f)

                radio = chans[0].radio
                assert radio is not None
                radio.carry(frame, arrive)

    # ------------------------------------------------------------------------ services
    def schedule(self, delay: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` on the loop after ``delay`` wall seconds (loop thread only)."""
        heapq.heappush(self._timers, (time.monotonic() + delay, next(self._timer_seq), fn))

    def call(self, fn: Callable[[], T], timeout: float = 10.0) -> T:
        """Run ``fn`` on the loop thread and return its result (from any other thread)."""
        if threading.current_thread() is getattr(self, "_thread", None):
            return fn()
        fut: Future[T] = Future()
        self._calls.put((fn, fut))
        with contextlib.suppress(BlockingIOError, OSError):
            self._wake_w.send(b"x")
        return fut.result(timeout)

    def request_stop(self) -> None:
        """End the loop: from any thread, or from a signal handler (it takes no lock, so a
        second signal arriving inside the first handler cannot deadlock it)."""
        self._stopping = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    # ---------------------------------------------------------------------------- loop
    def run(self) -> None:
        """Run until :meth:`request_stop` (call from the thread that owns the loop)."""
        self._thread = threading.current_thread()
        clock = self.clock
        clock.restart()
        while not self._stopping:
            now = time.monotonic()
            wake = clock.next_due_wall()
            if self._timers:
                wake = min(wake, self._timers[0][0])
            self._read_input(max(0.0, min(wake - now, 0.1)))
            self._run_calls()
            now = time.monotonic()
            while self._timers and self._timers[0][0] <= now:
                heapq.heappop(self._timers)[2]()
            steps = 0
            while clock.due(time.monotonic()) and steps < 50:
                if steps:
                    self._read_input(0.0)  # catching up: still take commands between steps
                self.step()
                steps += 1
        self._run_calls()

    def _read_input(self, timeout: float) -> None:
        for key, _ in self._sel.select(timeout):
            ep = key.data
            if ep is None:
                self._drain_wake()
            else:
                ep.read_ready()

    def _drain_wake(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, OSError):
            pass

    def _run_calls(self) -> None:
        while True:
            try:
                fn, fut = self._calls.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:
                fut.set_exception(exc)

    def step(self) -> None:
        """One simulation step: physics, events, telemetry."""
        clock = self.clock
        t = clock.advance()
        ev = self.fleet.step(clock.dt, t)
        vs = self.vehicles
        events: list[tuple[Any, str]] = [
            (ev.gps_fix, "on_gps_fix"),
            (ev.ekf_origin, "on_ekf_origin"),
            (ev.ekf_ready, "on_ekf_ready"),
            (ev.prearm_report, "on_prearm_report"),
            (ev.crashed, "on_crashed"),
            (ev.touchdown, "on_touchdown"),
            (ev.battery_empty, "on_battery_empty"),
            (ev.arrived, "on_arrived"),
            (ev.timer, "on_timer"),
            (ev.auto_disarm, "auto_disarm"),
        ]
        for indices, name in events:
            for i in indices.tolist():
                try:
                    getattr(vs[i].flight, name)()
                except Exception:
                    log.exception("vehicle %d: %s failed", vs[i].sysid, name)
        ri, si = self.streams.due(t)
        if ri.size:
            alive = self.fleet.alive
            links = self.stream_links
            for r, k in zip(ri.tolist(), si.tolist(), strict=True):
                v, ch = links[r]
                if alive[v.i] and ch.has_destinations:
                    try:
                        v.send_stream(k, ch)
                    except Exception:
                        log.exception("vehicle %d: telemetry %d failed", v.sysid, k)
        if t >= self._failsafe_at:  # the failsafes of every armed vehicle
            self._failsafe_at = t + 1.0 / FAILSAFE_HZ
            f = self.fleet
            for i in np.flatnonzero(f.armed & f.alive).tolist():
                try:
                    vs[i].failsafes.check(t)
                except Exception:
                    log.exception("vehicle %d: failsafe check failed", vs[i].sysid)
        for v in list(self._fenced):
            if v.alive:
                try:
                    v.fence.check(t)
                except Exception:
                    log.exception("vehicle %d: fence check failed", v.sysid)
        for v in list(self._uploads):
            try:
                v.mission.poll()
            except Exception:
                log.exception("vehicle %d: mission poll failed", v.sysid)
        if self.recorder is not None:
            self.recorder.sample(t, self.fleet)
        self.steps_run += 1

    # --------------------------------------------------------------------------- close
    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        for ep in self.endpoints:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(ep.sock)
            ep.close()
        self.endpoints.clear()
        for s in (self._wake_r, self._wake_w):
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(s)
            s.close()
        self._sel.close()

    # --------------------------------------------------------------------------- info
    def vehicle(self, sysid: int | None = None, index: int | None = None) -> Vehicle:
        """The vehicle with this ``index`` (0-based), or else this ``sysid``."""
        from sitl._errors import ControlError

        if index is not None:
            if isinstance(index, bool) or not isinstance(index, int):
                raise ControlError("index must be an integer")
            if not 0 <= index < len(self.vehicles):
                raise ControlError(f"no vehicle with index {index}")
            return self.vehicles[index]
        if sysid is None:
            raise ControlError("give a sysid or an index")
        found = self.by_sysid.get(sysid, [])
        if not found:
            raise ControlError(f"no vehicle with sysid {sysid}")
        if len(found) > 1:
            raise ControlError(f"sysid {sysid} is shared by several vehicles: give an index")
        return found[0]

    def describe(self) -> list[dict[str, Any]]:
        """One JSON-ready record per vehicle (what the CLI prints)."""
        out = []
        for v in self.vehicles:
            out.append(
                {
                    "sysid": v.sysid,
                    "index": v.i,
                    "host": self.opts.host,
                    "gcs_port": self.links[(v.i, "gcs")].endpoint.port,
                    "companion_port": self.links[(v.i, "companion")].endpoint.port,
                    "shared_gcs_port": self.shared.port if self.shared else None,
                    "control_port": self.control.port if self.control else None,
                    "home": {
                        "lat": v.config.home[0],
                        "lon": v.config.home[1],
                        "alt": v.config.home[2],
                    },
                    "signing": v.config.signing_key is not None,
                }
            )
        return out
