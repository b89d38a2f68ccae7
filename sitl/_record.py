"""Ground truth for soak tests: every vehicle's true position, sampled on simulated time.

``python -m sitl --record FILE [--record-every S]`` writes one row per vehicle every ``S``
simulated seconds (default 0.2) to ``FILE``. Rows are little-endian float64 records of
:data:`COLUMNS`::

    wall      time.time() when the sample was taken (to align with other processes' logs)
    sim       simulated seconds since the swarm started
    sysid     the vehicle's MAVLink system id
    lat, lon  true (noise-free) position, degrees
    alt       true altitude, metres AMSL
    airborne  1.0 when flying, else 0.0
    alive     1.0 unless the vehicle was killed

The file is truncated when recording starts, so it holds one run. Read it back with
``numpy.fromfile(FILE, dtype="<f8").reshape(-1, len(COLUMNS))``. The file is flushed every
sample, so a reader can follow a run while it goes.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import IO

import numpy as np

from sitl._errors import ConfigError
from sitl._fleet import Fleet
from sitl._geo import latlon_from_ne

log = logging.getLogger("sitl.record")
COLUMNS = ("wall", "sim", "sysid", "lat", "lon", "alt", "airborne", "alive")


class Recorder:
    """Writes a sample of every vehicle each ``every`` simulated seconds."""

    def __init__(self, path: str | Path, *, every: float, sysids: list[int]) -> None:
        if not every > 0:
            raise ConfigError(f"record interval must be > 0 simulated seconds, got {every}")
        try:
            self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed by close()
        except OSError as exc:
            raise ConfigError(f"cannot write the recording {path}: {exc.strerror}") from None
        self.every = float(every)
        self._next = 0.0
        self._sysids = np.asarray(sysids, dtype=np.float64)
        self.samples = 0

    def sample(self, t: float, fleet: Fleet) -> None:
        """Write a sample if one is due at simulated time ``t``."""
        if t < self._next:
            return
        self._next = (math.floor(t / self.every + 1e-9) + 1) * self.every
        pos = fleet.kin.pos
        lat, lon = latlon_from_ne(fleet.lat0, fleet.lon0, pos[:, 0], pos[:, 1])
        n = fleet.n
        rows = np.empty((n, len(COLUMNS)), dtype="<f8")
        rows[:, 0] = time.time()
        rows[:, 1] = t
        rows[:, 2] = self._sysids
        rows[:, 3] = lat
        rows[:, 4] = lon
        rows[:, 5] = fleet.alt0 + pos[:, 2]
        rows[:, 6] = fleet.kin.airborne
        rows[:, 7] = fleet.alive
        try:
            self._file.write(rows.tobytes())
            self._file.flush()
        except OSError as exc:  # a full disk ends the recording, not the swarm
            log.error("recording stopped after %d samples: %s", self.samples, exc)
            self._next = math.inf
            return
        self.samples += 1

    def close(self) -> None:
        try:
            self._file.close()
        except OSError as exc:  # what a full disk would not take is lost, said once
            log.error("recording closed with unwritten samples: %s", exc)
