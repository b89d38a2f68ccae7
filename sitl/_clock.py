"""Simulated time that runs ``speedup`` times faster than the wall clock, in fixed steps.

The simulation advances in steps of ``dt`` simulated seconds; step ``k`` is due at wall time
``start + k * dt / speedup``. When the process falls behind by more than ``max_lag`` wall
seconds the schedule is re-anchored (that time is lost, and shows in the real-time factor)
instead of sprinting to catch up.
"""

from __future__ import annotations

import time


class SimClock:
    def __init__(self, *, speedup: float, dt: float, max_lag: float = 0.5) -> None:
        if not speedup > 0:
            raise ValueError("speedup must be > 0")
        self.speedup = speedup
        self.dt = dt
        self.max_lag = max_lag
        self.now = 0.0
        self.steps = 0
        self.lost_sim_s = 0.0
        self._anchor_wall = time.monotonic()
        self._anchor_step = 0
        self.started_wall = self._anchor_wall
        self.paused = False  #: simulated time stands still (links and protocols still run)

    def restart(self, wall: float | None = None) -> None:
        self._anchor_wall = time.monotonic() if wall is None else wall
        self._anchor_step = self.steps
        self.started_wall = self._anchor_wall

    def pause(self) -> None:
        self.paused = True

    def resume(self) -> None:
        """Simulated time goes on from where it stood (no catching up on the pause)."""
        if self.paused:
            self.paused = False
            self._anchor_wall, self._anchor_step = time.monotonic(), self.steps

    def next_due_wall(self) -> float:
        if self.paused:
            return time.monotonic() + 0.1  # nothing is due: wake only for input and timers
        return self._anchor_wall + (self.steps + 1 - self._anchor_step) * self.dt / self.speedup

    def due(self, wall: float) -> bool:
        """True when the next step should run now (re-anchoring if far behind)."""
        if self.paused:
            return False
        due_at = self.next_due_wall()
        if wall < due_at:
            return False
        if wall - due_at > self.max_lag:
            behind_steps = int((wall - due_at) * self.speedup / self.dt)
            self.lost_sim_s += behind_steps * self.dt
            self._anchor_wall = wall
            self._anchor_step = self.steps
        return True

    def advance(self) -> float:
        self.steps += 1
        self.now = self.steps * self.dt
        return self.now

    def real_time_factor(self, wall: float | None = None) -> float:
        elapsed = (time.monotonic() if wall is None else wall) - self.started_wall
        return self.now / elapsed if elapsed > 0 else 0.0
