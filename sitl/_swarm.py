"""The public Python API: :class:`Swarm`, usable with ``with`` (thread) or ``async with``.

The engine runs on its own thread; every method here is thread-safe and returns once the
engine has done the work (a few milliseconds). ``run()`` instead runs the engine on the
calling thread until :meth:`stop` (the CLI does this).
"""

from __future__ import annotations

import asyncio
import socket
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

from sitl._config import (
    Home,
    VehicleConfig,
    build_vehicle_configs,
    load_config_file,
    parse_home,
)
from sitl._control import Controls
from sitl._core import CoreOptions, SwarmCore
from sitl._errors import ConfigError, SitlError
from sitl._link import Addr
from sitl._radio import RadioModel, RadioPlan, parse_radio
from sitl._vehicle import Vehicle

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class VehicleInfo:
    """Where to reach one vehicle."""

    sysid: int
    index: int
    host: str
    gcs_port: int
    companion_port: int
    home: Home

    @property
    def gcs_url(self) -> str:
        """pymavlink connection string for the GCS link."""
        return f"udpout:{self.host}:{self.gcs_port}"

    @property
    def companion_url(self) -> str:
        return f"udpout:{self.host}:{self.companion_port}"


def parse_addr(text: str) -> Addr:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ConfigError(f"address must be HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise ConfigError(f"port must be a number in {text!r}") from None
    if not 0 < number < 65536:
        raise ConfigError(f"port out of range in {text!r}")
    try:
        return socket.gethostbyname(host), number
    except OSError:
        raise ConfigError(f"cannot resolve host in {text!r}") from None


class Swarm:
    """N simulated ArduCopters in this process.

    Keyword arguments (the CLI flags have the same names):

    - ``vehicles``: how many (default: the number of vehicle entries in ``config``)
    - ``home``: ``(lat, lon[, alt])`` or ``"LAT,LON[,ALT]"``; default pads are spread on a
      5 m grid around it (``config`` may give every vehicle its own ``home``)
    - ``base_port``: vehicle ``i`` listens on ``base_port + 10*i`` (GCS) and ``+1``
      (companion); ``0`` takes free ports (see :attr:`vehicles`)
    - ``speedup``: simulated seconds per wall second
    - ``config``: a JSON/TOML file path or an already-parsed mapping (see ``sitl._config``)
    - ``vehicle_configs``: explicit per-vehicle configs (instead of vehicles/home/config)
    - ``out``: ``"HOST:PORT"`` addresses every GCS link also streams to
    - ``shared_gcs_port``: one extra port serving every vehicle (demultiplexed by sysid)
    - ``control_port``: JSON fault/control channel port (0 = any free port)
    - ``seed``: seeds wind, GPS noise, packet faults and stream phases
    - ``record``: append every vehicle's true position to this file every ``record_every``
      simulated seconds (ground truth for soak tests; format in :mod:`sitl._record`)
    - ``radio``: the link model between the GCS links and the ground (:mod:`sitl._radio`): a
      mapping like the config's ``[radio]`` table, or ``"latency_ms=20,bytes_per_s=7200"``;
      default: the config's ``[radio]``, else loopback-fast
    """

    def __init__(
        self,
        *,
        vehicles: int | None = None,
        home: Sequence[float] | str | None = None,
        base_port: int = 5760,
        speedup: float = 1.0,
        config: str | Path | Mapping[str, Any] | None = None,
        vehicle_configs: Sequence[VehicleConfig] | None = None,
        out: Sequence[str] = (),
        shared_gcs_port: int | None = None,
        control_port: int | None = None,
        host: str = "127.0.0.1",
        seed: int = 0,
        step_hz: float = 20.0,
        record: str | Path | None = None,
        record_every: float = 0.2,
        radio: str | Mapping[str, Any] | RadioPlan | None = None,
    ) -> None:
        data: Mapping[str, Any] | None = None
        if vehicle_configs is not None:
            configs = list(vehicle_configs)
        else:
            data = load_config_file(config) if isinstance(config, str | Path) else config
            home_t = parse_home(home) if home is not None else None
            configs = build_vehicle_configs(vehicles=vehicles, home=home_t, config=data, seed=seed)
        if radio is None and data is not None and "radio" in data:
            radio = data["radio"]
        if radio is None:
            radio_plan = RadioPlan(RadioModel())
        elif isinstance(radio, RadioPlan):
            radio_plan = radio
        else:
            where = "radio" if data is None or "radio" not in data else "config [radio]"
            radio_plan = parse_radio(dict(radio) if isinstance(radio, Mapping) else radio, where)
        if not 0 <= base_port < 65536:
            raise ConfigError(f"base port out of range: {base_port}")
        if not (isinstance(speedup, int | float) and speedup > 0):
            raise ConfigError(f"speedup must be > 0, got {speedup!r}")
        if not 1.0 <= step_hz <= 1000.0:
            raise ConfigError(f"step_hz must be within 1..1000, got {step_hz}")
        self.options = CoreOptions(
            configs=configs, host=host, base_port=base_port, speedup=float(speedup),
            outs=[parse_addr(o) for o in out], shared_gcs_port=shared_gcs_port,
            control_port=control_port, seed=seed, step_hz=step_hz,
            record=None if record is None else str(record), record_every=record_every,
            radio=radio_plan,
        )  # fmt: skip
        self._core: SwarmCore | None = None
        self._thread: threading.Thread | None = None
        self._controls: Controls | None = None

    # ----------------------------------------------------------------------- lifecycle
    def open(self) -> SwarmCore:
        """Bind every socket (raises :class:`SitlError` if a port is taken)."""
        if self._core is None:
            self._core = SwarmCore(self.options)
            self._controls = Controls(self._core)
        return self._core

    def start(self) -> Swarm:
        """Bind and run the engine on a background thread."""
        core = self.open()
        if self._thread is None:
            self._thread = threading.Thread(target=core.run, name="sitl-swarm", daemon=True)
            self._thread.start()
        return self

    def run(self) -> None:
        """Bind and run the engine on this thread until :meth:`stop` (from another thread
        or a signal handler)."""
        core = self.open()
        try:
            core.run()
        finally:
            core.close()

    def stop(self) -> None:
        core = self._core
        if core is None:
            return
        core.request_stop()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
            core.close()
            self._core = None

    def __enter__(self) -> Swarm:
        return self.start()

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    async def __aenter__(self) -> Swarm:
        await asyncio.to_thread(self.start)
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        await asyncio.to_thread(self.stop)

    # ---------------------------------------------------------------------------- info
    def _need(self) -> tuple[SwarmCore, Controls]:
        if self._core is None or self._controls is None:
            raise SitlError("the swarm is not started")
        return self._core, self._controls

    @property
    def vehicles(self) -> list[VehicleInfo]:
        core, _ = self._need()
        return [
            VehicleInfo(
                sysid=d["sysid"],
                index=d["index"],
                host=d["host"],
                gcs_port=d["gcs_port"],
                companion_port=d["companion_port"],
                home=(d["home"]["lat"], d["home"]["lon"], d["home"]["alt"]),
            )
            for d in core.describe()
        ]

    def describe(self) -> list[dict[str, Any]]:
        """The records the CLI prints, one per vehicle."""
        core, _ = self._need()
        return core.describe()

    @property
    def shared_gcs_port(self) -> int | None:
        core, _ = self._need()
        return core.shared.port if core.shared else None

    @property
    def control_port(self) -> int | None:
        core, _ = self._need()
        return core.control.port if core.control else None

    def sim_time(self) -> float:
        core, _ = self._need()
        return core.clock.now

    def ping(self) -> dict[str, Any]:
        core, c = self._need()
        return core.call(c.ping)

    def _on(self, sysid: int | None, index: int | None, fn: Callable[[Vehicle], T]) -> T:
        core, _ = self._need()
        return core.call(lambda: fn(core.vehicle(sysid, index)))

    def state(self, sysid: int | None = None, *, index: int | None = None) -> dict[str, Any]:
        """True state of a vehicle (not what it reports): position, mode, battery, faults."""
        _, c = self._need()
        return self._on(sysid, index, c.state)

    # -------------------------------------------------------------------------- faults
    # Every method picks the vehicle by ``sysid`` or by ``index`` (0-based).
    def kill(self, sysid: int | None = None, *, index: int | None = None) -> None:
        """The vehicle goes silent and loses thrust (a flying one falls)."""
        _, c = self._need()
        self._on(sysid, index, c.kill)

    def revive(self, sysid: int | None = None, *, index: int | None = None) -> None:
        """Reboot a killed vehicle where it lies (disarmed, STABILIZE, waiting for GPS)."""
        _, c = self._need()
        self._on(sysid, index, c.revive)

    def set_link_fault(
        self,
        sysid: int | None = None,
        link: str = "gcs",
        *,
        index: int | None = None,
        cut: bool | None = None,
        drop: float | None = None,
        duplicate: float | None = None,
        reorder: float | None = None,
        corrupt: float | None = None,
    ) -> dict[str, Any]:
        """Set faults of one link ("gcs", "companion", "shared"); unspecified ones are kept.
        Percentages 0..100 apply to each direction. Returns the link's fault settings."""
        _, c = self._need()
        given = dict(cut=cut, drop=drop, duplicate=duplicate, reorder=reorder, corrupt=corrupt)
        fields = {k: v for k, v in given.items() if v is not None}
        return self._on(sysid, index, lambda v: c.set_link_fault(v, link, **fields))

    def clear_link_faults(
        self, sysid: int | None = None, link: str | None = None, *, index: int | None = None
    ) -> None:
        _, c = self._need()
        self._on(sysid, index, lambda v: c.clear_link_faults(v, link))

    def drain_battery(
        self,
        sysid: int | None = None,
        *,
        index: int | None = None,
        factor: float | None = None,
        to_percent: float | None = None,
    ) -> None:
        """Multiply the power draw by ``factor`` and/or set the charge to ``to_percent``."""
        _, c = self._need()
        self._on(sysid, index, lambda v: c.drain_battery(v, factor=factor, to_percent=to_percent))

    def fail_battery(self, sysid: int | None = None, *, index: int | None = None) -> None:
        """The battery fails: power lost (a flying vehicle falls), reported as FAILED."""
        _, c = self._need()
        self._on(sysid, index, c.fail_battery)

    def recharge(
        self, sysid: int | None = None, *, index: int | None = None, seconds: float = 0.0
    ) -> None:
        """Full battery (with ``seconds``: charged at the rate that fills an empty one in that
        time); only while disarmed on the ground (else :class:`ControlError`)."""
        _, c = self._need()
        self._on(sysid, index, lambda v: c.recharge(v, seconds))

    def set_radio(
        self, sysid: int | None = None, *, index: int | None = None, radio: int | None = None,
        **values: float,
    ) -> list[dict[str, Any]]:  # fmt: skip
        """Change the link model (:class:`sitl._radio.RadioModel` figures, e.g.
        ``latency_ms=20``) of every radio, or of the one behind a vehicle, or radio number
        ``radio``. Returns the radios' states (figures and counters)."""
        core, c = self._need()
        return core.call(lambda: c.set_radio(sysid, index, radio, values))

    def radios(self) -> list[dict[str, Any]]:
        """Every radio's model and counters (packets, bytes, air time, load, drops)."""
        core, c = self._need()
        return core.call(c.radios)

    def clear_faults(self, sysid: int | None = None, *, index: int | None = None) -> None:
        """Clear every fault of one vehicle, or of all vehicles when none is given."""
        core, c = self._need()
        if sysid is None and index is None:
            core.call(c.clear_faults)
        else:
            self._on(sysid, index, c.clear_faults)
