"""The radio link model: what a telemetry radio does to the bytes between a vehicle and its GCS.

Loopback UDP is free and instant; a field radio is neither. A :class:`RadioModel` says how one
radio behaves, a :class:`Radio` is one such radio carrying packets:

- **latency**: every packet arrives ``latency_ms`` (+ up to ``jitter_ms``, uniform) after it
  left the air; a radio delivers in order, so jitter never reorders;
- **bandwidth**: ``bytes_per_s`` of air time (0 = unlimited), shared by both directions and by
  every vehicle behind the radio (one ground radio serving a swarm: a SiK radio's 57.6 kbit/s
  carries about 7 kB/s). Packets wait their turn; a packet that would make the bytes waiting
  exceed ``queue_bytes`` is dropped (a radio's buffer is small), counted as ``queue_drops``;
- **loss** and **duplication**: a share (0..100 %) of packets lost in the air (after their air
  time) or delivered twice.

Figures are in simulated time, as the telemetry rates are: at speedup 10 a radio of 7 200 B/s
carries 72 000 bytes per wall second, and 20 ms of latency take 2 wall milliseconds. With the
default model (every figure 0) a packet passes straight through, as before the model existed.
"""

from __future__ import annotations

import logging
import math
import random
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any

from sitl._errors import ConfigError, ControlError

Deliver = Callable[[bytes], None]
Scheduler = Callable[[float, Callable[[], None]], None]

log = logging.getLogger("sitl.radio")
DEFAULT_QUEUE_BYTES = 4096.0  #: a SiK radio buffers a few kB before it drops


@dataclass(slots=True)
class RadioModel:
    """How one radio behaves (see the module docstring). Times in simulated milliseconds."""

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    bytes_per_s: float = 0.0  #: 0: unlimited
    queue_bytes: float = DEFAULT_QUEUE_BYTES
    loss: float = 0.0  #: per cent of packets
    duplicate: float = 0.0  #: per cent of packets

    @property
    def active(self) -> bool:
        return bool(
            self.latency_ms or self.jitter_ms or self.bytes_per_s or self.loss or self.duplicate
        )

    def update(self, **values: Any) -> None:
        """Change the given figures, keep the others; raises :class:`ControlError` (nothing
        changes) when one is not a number in its range."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ControlError(
                f"unknown radio setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
            )
        for name, value in values.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ControlError(f"radio {name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value >= 0):
                raise ControlError(f"radio {name} must be a finite number >= 0, got {value!r}")
            if name in ("loss", "duplicate") and value > 100:
                raise ControlError(f"radio {name} is a percentage (0..100), got {value!r}")
            if name == "queue_bytes" and value < 280:
                raise ControlError(
                    f"radio queue_bytes must hold one MAVLink frame (>= 280), got {value!r}"
                )
        for name, value in values.items():
            setattr(self, name, float(value))

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True, slots=True)
class RadioPlan:
    """The radios of a swarm: every one starts with ``model``; ``per_radio`` vehicles share
    each (vehicle ``i`` is behind radio ``i // per_radio``); 0: all behind one."""

    model: RadioModel
    per_radio: int = 0

    def radios(self, vehicles: int) -> int:
        return 1 if self.per_radio <= 0 else -(-vehicles // self.per_radio)

    def radio_of(self, i: int) -> int:
        return 0 if self.per_radio <= 0 else i // self.per_radio


def parse_radio(raw: Any, where: str = "config [radio]") -> RadioPlan:
    """A ``[radio]`` table (or a ``--radio`` text ``"latency_ms=20,bytes_per_s=7200"``):
    the :class:`RadioModel` figures and ``per_radio``. Raises :class:`ConfigError`."""
    if isinstance(raw, str):
        items: dict[str, Any] = {}
        for part in (p.strip() for p in raw.split(",")):
            if not part:
                continue
            key, sep, value = part.partition("=")
            if not sep:
                raise ConfigError(f"{where}: {part!r} is not KEY=VALUE (e.g. latency_ms=20)")
            try:
                items[key.strip()] = float(value)
            except ValueError:
                raise ConfigError(
                    f"{where}: {key.strip()} must be a number, got {value!r}"
                ) from None
        raw = items
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} must be a table/object")
    values = dict(raw)
    per = values.pop("per_radio", 0)
    if isinstance(per, float) and per.is_integer():
        per = int(per)
    if isinstance(per, bool) or not isinstance(per, int) or per < 0:
        raise ConfigError(f"{where}: per_radio must be a whole number >= 0 (0: one radio for all)")
    model = RadioModel()
    try:
        model.update(**values)
    except ControlError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return RadioPlan(model, per)


class Radio:
    """One radio: a shared air-time budget and an in-order delivery queue (loop thread only).

    ``schedule(delay_wall_s, fn)`` runs ``fn`` later on the loop; ``speedup`` converts the
    model's simulated figures to wall time.
    """

    def __init__(
        self, model: RadioModel, *, name: str, speedup: float, schedule: Scheduler, seed: int
    ) -> None:
        self.model = RadioModel(**model.as_dict())  # its own: the control channel changes one
        self._active = self.model.active
        self.name = name
        self.speedup = speedup
        self._schedule = schedule
        self._rng = random.Random(seed)
        self._busy_until = 0.0  #: wall time the air is free again
        self._last_arrival = 0.0  #: wall time the last packet is (or was) delivered
        self._pending: deque[tuple[float, Deliver, bytes]] = deque()
        self._started = time.monotonic()
        self.packets = 0
        self.bytes = 0
        self.air_s = 0.0  #: simulated seconds of air time used
        self.queue_drops = 0
        self.lost = 0
        self.duplicated = 0

    def configure(self, **values: Any) -> dict[str, float]:
        """Change figures of the model (:meth:`RadioModel.update`); returns the model."""
        self.model.update(**values)
        self._active = self.model.active
        return self.model.as_dict()

    def reset_counters(self) -> None:
        self._started = time.monotonic()
        self.packets = self.bytes = self.queue_drops = self.lost = self.duplicated = 0
        self.air_s = 0.0

    def carry(self, data: bytes, deliver: Deliver) -> None:
        """Put ``data`` on the air; ``deliver(data)`` runs when (and if) it arrives."""
        if not self._active:
            self.packets += 1
            self.bytes += len(data)
            deliver(data)
            return
        m = self.model
        now = time.monotonic()
        n = len(data)
        done = now
        if m.bytes_per_s > 0:
            rate = m.bytes_per_s * self.speedup  # bytes per wall second
            start = self._busy_until if self._busy_until > now else now
            if (start - now) * rate + n > m.queue_bytes:
                self.queue_drops += 1
                return
            done = self._busy_until = start + n / rate
            self.air_s += n / m.bytes_per_s
        self.packets += 1
        self.bytes += n
        rnd = self._rng.random
        if m.loss > 0 and rnd() * 100.0 < m.loss:
            self.lost += 1
            return
        delay_ms = m.latency_ms + (m.jitter_ms * rnd() if m.jitter_ms > 0 else 0.0)
        arrive = done + delay_ms / 1000.0 / self.speedup
        if arrive < self._last_arrival:
            arrive = self._last_arrival  # in order: a radio is one queue
        self._last_arrival = arrive
        copies = 2 if m.duplicate > 0 and rnd() * 100.0 < m.duplicate else 1
        self.duplicated += copies - 1
        if arrive <= now and not self._pending:
            for _ in range(copies):
                deliver(data)
            return
        was_idle = not self._pending
        for _ in range(copies):
            self._pending.append((arrive, deliver, data))
        if was_idle:
            self._schedule(arrive - now, self._flush)

    def _flush(self) -> None:
        pending = self._pending
        now = time.monotonic()
        while pending and pending[0][0] <= now + 1e-4:
            _, deliver, data = pending.popleft()
            try:
                deliver(data)
            except Exception:  # one packet's handler must not stall the radio's queue
                log.exception("%s: delivering a packet failed", self.name)
        if pending:
            self._schedule(max(0.0, pending[0][0] - now), self._flush)

    def load(self) -> float:
        """Share of the air time used since the counters started (0 without a bandwidth)."""
        sim_elapsed = (time.monotonic() - self._started) * self.speedup
        return self.air_s / sim_elapsed if sim_elapsed > 0 else 0.0

    def state(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "model": self.model.as_dict(),
            "packets": self.packets,
            "bytes": self.bytes,
            "air_s": round(self.air_s, 6),
            "load": round(self.load(), 6),
            "queue_drops": self.queue_drops,
            "lost": self.lost,
            "duplicated": self.duplicated,
            "waiting": len(self._pending),
        }
