"""Packet-level link faults: cut, drop, duplicate, reorder and corrupt a share of packets.

A :class:`LinkFaults` is the configuration of one link of one vehicle (both directions); a
:class:`FaultInjector` turns one packet into what actually gets through: nothing, the packet,
two copies, a delayed copy (which then arrives after later packets: reordering) or a copy with
one flipped bit (which fails its CRC at the receiver).
"""

from __future__ import annotations

import math
import random
from dataclasses import asdict, dataclass

from sitl._errors import ControlError

REORDER_DELAY_S = (0.03, 0.15)
_PERCENT_FIELDS = ("drop", "duplicate", "reorder", "corrupt")


@dataclass(slots=True)
class LinkFaults:
    """Fault settings of one link. Percentages are 0..100 of packets, per direction."""

    cut: bool = False
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0

    @property
    def active(self) -> bool:
        return self.cut or any(getattr(self, f) > 0 for f in _PERCENT_FIELDS)

    def update(
        self,
        *,
        cut: bool | None = None,
        drop: float | None = None,
        duplicate: float | None = None,
        reorder: float | None = None,
        corrupt: float | None = None,
    ) -> None:
        """Change the given settings, keep the others. Raises :class:`ControlError`."""
        values = {"drop": drop, "duplicate": duplicate, "reorder": reorder, "corrupt": corrupt}
        for name, value in values.items():
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ControlError(f"{name} must be a percentage, got {value!r}")
            if not (math.isfinite(value) and 0.0 <= value <= 100.0):
                raise ControlError(f"{name} must be within 0..100, got {value!r}")
        if cut is not None and not isinstance(cut, bool):
            raise ControlError(f"cut must be true or false, got {cut!r}")
        if cut is not None:
            self.cut = cut
        for name, value in values.items():
            if value is not None:
                setattr(self, name, float(value))

    def clear(self) -> None:
        self.cut = False
        for name in _PERCENT_FIELDS:
            setattr(self, name, 0.0)

    def as_dict(self) -> dict[str, float | bool]:
        return asdict(self)


class FaultInjector:
    """Applies one link's :class:`LinkFaults` to packets with its own seeded RNG."""

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.faults = faults
        self._rng = random.Random(seed)
        self.dropped = 0
        self.duplicated = 0
        self.reordered = 0
        self.corrupted = 0

    def apply(self, data: bytes) -> list[tuple[float, bytes]]:
        """What to deliver for ``data``: ``(delay_seconds, bytes)`` pairs, maybe none."""
        f = self.faults
        if f.cut:
            self.dropped += 1
            return []
        rnd = self._rng.random
        if f.drop > 0 and rnd() * 100.0 < f.drop:
            self.dropped += 1
            return []
        if f.corrupt > 0 and rnd() * 100.0 < f.corrupt and data:
            buf = bytearray(data)
            pos = self._rng.randrange(len(buf))
            buf[pos] ^= 1 << self._rng.randrange(8)
            data = bytes(buf)
            self.corrupted += 1
        delay = 0.0
        if f.reorder > 0 and rnd() * 100.0 < f.reorder:
            delay = self._rng.uniform(*REORDER_DELAY_S)
            self.reordered += 1
        out = [(delay, data)]
        if f.duplicate > 0 and rnd() * 100.0 < f.duplicate:
            out.append((delay, data))
            self.duplicated += 1
        return out

    def counters(self) -> dict[str, int]:
        return {
            "dropped": self.dropped,
            "duplicated": self.duplicated,
            "reordered": self.reordered,
            "corrupted": self.corrupted,
        }
