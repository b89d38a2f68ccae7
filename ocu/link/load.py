"""A link's measured load: bytes heard and sent per second over the last few seconds.

Counted per endpoint by the hub (every frame in and out, whole MAVLink frames), kept in
one-second buckets of the wall clock so :meth:`LinkLoad.rate` costs O(window), not O(frames).
Thread-safe enough for counters: a lost increment under a race is one frame in a window.
"""

from __future__ import annotations

import time
from collections.abc import Callable

WINDOW_S = 5  #: seconds the rate is averaged over


class LinkLoad:
    """Bytes per wall second in and out of one endpoint, over the last :data:`WINDOW_S`."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._buckets = [0] * (WINDOW_S + 1)
        self._second = int(clock())
        self._since = clock()
        self.total_in = 0
        self.total_out = 0

    def _roll(self, now: float) -> None:
        second = int(now)
        gap = second - self._second
        if gap <= 0:
            return
        b = self._buckets
        for k in range(1, min(gap, len(b)) + 1):
            b[(self._second + k) % len(b)] = 0
        self._second = second

    def heard(self, nbytes: int) -> None:
        now = self._clock()
        self._roll(now)
        self._buckets[int(now) % len(self._buckets)] += nbytes
        self.total_in += nbytes

    def sent(self, nbytes: int) -> None:
        now = self._clock()
        self._roll(now)
        self._buckets[int(now) % len(self._buckets)] += nbytes
        self.total_out += nbytes

    def rate(self) -> float:
        """Bytes per wall second over the last whole seconds (the current one left out)."""
        now = self._clock()
        self._roll(now)
        b = self._buckets
        current = int(now) % len(b)
        span = min(WINDOW_S, max(1, int(now - self._since)))
        total = sum(b[(current - k) % len(b)] for k in range(1, span + 1))
        return total / span
