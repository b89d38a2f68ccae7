"""Telemetry log in MAVProxy's ``.tlog`` format: 8-byte big-endian microseconds since the
Unix epoch, then the raw MAVLink packet, for every packet sent or received."""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path


class TlogWriter:
    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = path.open("ab", buffering=64 * 1024)
        self._lock = threading.Lock()

    def write(self, packet: bytes, at: float | None = None) -> None:
        stamp = struct.pack(">Q", int((time.time() if at is None else at) * 1e6))
        with self._lock:
            self._f.write(stamp + packet)

    def flush(self) -> None:
        with self._lock:
            self._f.flush()

    def close(self) -> None:
        with self._lock:
            self._f.close()
