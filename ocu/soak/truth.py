"""Ground truth of a soak run: the true positions ``sitl --record`` wrote, in the plan's frame.

The recording holds one row per vehicle per sample (see :mod:`sitl._record`); here it becomes
arrays indexed ``[sample, airframe]`` with positions in the plan's local ENU frame (metres, up
relative to home), so every figure of the report is computed in the frame the certificate uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocu.errors import OcuError
from ocu.planning.geodesy import FloatArray, LocalFrame

#: the recording's columns, as ``sitl._record.COLUMNS`` writes them (ocu does not import sitl)
COLUMNS = ("wall", "sim", "sysid", "lat", "lon", "alt", "airborne", "alive")
_COL = {name: i for i, name in enumerate(COLUMNS)}


@dataclass(frozen=True)
class Truth:
    """Samples ``s`` of airframes ``a`` (column order of :attr:`sysids`)."""

    sim: FloatArray  #: (S,) simulated seconds
    wall: FloatArray  #: (S,) wall-clock time.time() of each sample
    sysids: tuple[int, ...]  #: (A,)
    pos: FloatArray  #: (S, A, 3) east, north, up (m, up relative to home)
    airborne: np.ndarray  #: (S, A) bool
    alive: np.ndarray  #: (S, A) bool

    @property
    def samples(self) -> int:
        return int(self.sim.size)

    @property
    def duration_s(self) -> float:
        return float(self.sim[-1] - self.sim[0]) if self.sim.size > 1 else 0.0

    def column(self, sysid: int) -> int:
        return self.sysids.index(sysid)

    def sim_at_wall(self, wall: FloatArray | float) -> FloatArray:
        """Simulated time at wall-clock times (for events other processes logged)."""
        return np.asarray(np.interp(wall, self.wall, self.sim), dtype=np.float64)


def load_truth(path: Path, frame: LocalFrame, *, home_alt_amsl: float = 0.0) -> Truth:
    """Read a recording; a torn last sample (the recorder was killed mid-write) is dropped."""
    try:
        raw = np.fromfile(path, dtype="<f8")
    except OSError as exc:
        raise OcuError(f"cannot read the recording {path}: {exc}") from None
    width = len(COLUMNS)
    rows = raw[: raw.size - raw.size % width].reshape(-1, width)
    if rows.shape[0] == 0:
        raise OcuError(f"the recording {path} is empty: did sitl run with --record?")
    sysids = rows[rows[:, _COL["sim"]] == rows[0, _COL["sim"]], _COL["sysid"]]
    a = int(sysids.size)
    cube = rows[: rows.shape[0] - rows.shape[0] % a].reshape(-1, a, width)
    if not np.all(cube[:, :, _COL["sysid"]] == sysids[None, :]):
        raise OcuError(f"the recording {path} is not one row per vehicle per sample")
    sim = cube[:, 0, _COL["sim"]]
    if sim.size > 1 and not np.all(np.diff(sim) > 0):
        raise OcuError(f"the recording {path} does not advance in time: is it two runs in one?")
    enu = frame.to_enu(cube[:, :, _COL["lat"]], cube[:, :, _COL["lon"]])
    enu[..., 2] = cube[:, :, _COL["alt"]] - home_alt_amsl
    return Truth(
        sim=cube[:, 0, _COL["sim"]].copy(),
        wall=cube[:, 0, _COL["wall"]].copy(),
        sysids=tuple(int(s) for s in sysids),
        pos=enu,
        airborne=cube[:, :, _COL["airborne"]] > 0.5,
        alive=cube[:, :, _COL["alive"]] > 0.5,
    )
