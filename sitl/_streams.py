"""Which messages each link streams at what rate: ArduCopter 4.5.5's defaults and requests.

As on ArduCopter SITL with its ``SRn_*`` parameters at their default 0, a link streams nothing
but HEARTBEAT (1 Hz) and TIMESYNC (every 10 s) until a client asks: MAV_CMD_SET_MESSAGE_INTERVAL
(one message), REQUEST_DATA_STREAM (a group: :data:`DATA_STREAMS`, ArduCopter's groups less
the messages the stand-in does not build) or MAV_CMD_REQUEST_MESSAGE (one message, once).
Intervals belong to the link the request came in on, not to the vehicle: a ground station's
request does not make the companion's link chatty. Rates are in simulated time.

One row per link (channel) of every vehicle; :meth:`Streams.due` finds what is due with array
operations, so idle links cost almost nothing.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl._physics import FloatArr, IntArr

M = mavlink

# (message id, default rate Hz in simulated time; 0 = only on request)
STREAM_RATES: list[tuple[int, float]] = [
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    (M.MAVLINK_MSG_ID_TIMESYNC, 0.1),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 0.0),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 0.0),
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0.0),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 0.0),
    (M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.0),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 0.0),
    (M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.0),
    (M.MAVLINK_MSG_ID_ATTITUDE, 0.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 0.0),
    (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0.0),
    (M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 0.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 0.0),
    (M.MAVLINK_MSG_ID_WIND, 0.0),
    (M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 0.0),
]
STREAM_IDS: list[int] = [msgid for msgid, _ in STREAM_RATES]
STREAM_INDEX = {msgid: k for k, msgid in enumerate(STREAM_IDS)}
_TIMESYNC = STREAM_INDEX[M.MAVLINK_MSG_ID_TIMESYNC]


def _group(*msgids: int) -> list[int]:
    return [STREAM_INDEX[m] for m in msgids]


_EXTENDED_STATUS = (
    M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_GPS_RAW_INT,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
)  # fmt: skip
_EXTRA3 = (
    M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_WIND, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
    M.MAVLINK_MSG_ID_BATTERY_STATUS,
)  # fmt: skip
DATA_STREAMS: dict[int, list[int]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: _group(*_EXTENDED_STATUS),
    M.MAV_DATA_STREAM_POSITION: _group(
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    ),
    M.MAV_DATA_STREAM_EXTRA1: _group(M.MAVLINK_MSG_ID_ATTITUDE),
    M.MAV_DATA_STREAM_EXTRA2: _group(M.MAVLINK_MSG_ID_VFR_HUD),
    M.MAV_DATA_STREAM_EXTRA3: _group(*_EXTRA3),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = sorted({k for v in DATA_STREAMS.values() for k in v})


class Streams:
    """Per-link, per-message intervals and due times (arrays ``(links, messages)``)."""

    def __init__(self, rows: int, seed: int = 0) -> None:
        rates = np.array([hz for _, hz in STREAM_RATES])
        self.default: FloatArr = np.where(rates > 0, 1.0 / np.maximum(rates, 1e-12), np.inf)
        self.interval: FloatArr = np.tile(self.default, (rows, 1))
        self.next_due: FloatArr = np.full((rows, len(STREAM_RATES)), np.inf)
        self._rng = np.random.default_rng(seed)
        for r in range(rows):
            self.reset(r, 0.0)

    def reset(self, r: int, t: float) -> None:
        """Back to default rates (boot): HEARTBEAT with a random phase so links do not burst
        together, TIMESYNC first after one interval (ArduPilot's first is 10 s after boot)."""
        self.interval[r] = self.default
        iv = self.interval[r]
        phase = self._rng.random(len(iv)) * np.where(np.isfinite(iv), iv, 0.0)
        phase[_TIMESYNC] = iv[_TIMESYNC]
        self.next_due[r] = np.where(np.isfinite(iv), t + phase, np.inf)

    def interval_of(self, r: int, msgid: int) -> float | None:
        """Seconds between two ``msgid`` on link ``r`` (inf: not sent); None: not streamable."""
        k = STREAM_INDEX.get(msgid)
        return None if k is None else float(self.interval[r, k])

    def set_interval(self, r: int, msgid: int, seconds: float | None, t: float) -> bool:
        """``seconds`` None = default, inf = off. False if the message cannot be streamed."""
        k = STREAM_INDEX.get(msgid)
        if k is None:
            return False
        value = self.default[k] if seconds is None else seconds
        self.interval[r, k] = value
        self.next_due[r, k] = t if math.isfinite(value) else np.inf
        return True

    def set_data_stream(self, r: int, stream_id: int, hz: float, t: float) -> None:
        for k in DATA_STREAMS.get(stream_id, []):
            self.interval[r, k] = 1.0 / hz if hz > 0 else np.inf
            self.next_due[r, k] = t if hz > 0 else np.inf

    def due(self, t: float) -> tuple[IntArr, IntArr]:
        """Link rows and message indices due at ``t``; their next due time is advanced."""
        mask = self.next_due <= t
        if not mask.any():
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        ri, si = np.nonzero(mask)
        nd = self.next_due[ri, si] + self.interval[ri, si]
        self.next_due[ri, si] = np.where(nd <= t, t + self.interval[ri, si], nd)
        return ri, si
