"""Blocks of UDP ports on 127.0.0.1 that one stand-in stack owns while it runs.

A stand-in stack (``sitl`` with vehicle ``i`` on ``P + 10 i``, its agents, ``ocu serve``) binds
its ports a moment after it chose them. Two stacks that choose at once (a campaign's soaks on
one machine, benches beside tests) would choose the same free block and one would fail to bind.
So a block is *reserved*: every chunk of ``CHUNK`` ports it covers is an ``flock``-ed file in
``LOCK_DIR``, held by the process that reserved it until it releases the block or dies (the
kernel drops the locks of a dead process: nothing stays reserved after a crash). Blocks are
taken below the kernel's ephemeral range first, where no socket bound to port 0 lands.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

CHUNK = 50  #: ports per lock file
FIRST = 20000  #: the lowest port a block starts at
LOCK_DIR = Path(tempfile.gettempdir()) / "circulant-swarm-ports"


def ephemeral_range() -> tuple[int, int]:
    """The kernel's ephemeral port range (where ``bind(port 0)`` lands); Linux's default when
    it cannot be read."""
    try:
        lo, hi = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(lo), int(hi)
    except (OSError, ValueError):
        return 32768, 60999


def _candidates(width: int) -> Iterator[int]:
    """Chunk-aligned bases: below the ephemeral range, above it, then inside it."""
    lo, hi = ephemeral_range()
    first = -(-FIRST // CHUNK) * CHUNK
    above = -(-(hi + 1) // CHUNK) * CHUNK
    inside = -(-max(lo, FIRST) // CHUNK) * CHUNK
    spans = [(first, lo), (above, 65536), (inside, hi + 1)]
    for start, end in spans:
        yield from range(start, end - width + 1, CHUNK)


def _bindable(base: int, width: int) -> bool:
    for p in range(base, base + width):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", p))
            except OSError:
                return False
    return True


@dataclass
class PortBlock:
    """``width`` consecutive UDP ports from ``base``, reserved until :meth:`release`."""

    base: int
    width: int
    _locks: list[int] = field(default_factory=list, repr=False)

    def release(self) -> None:
        for fd in self._locks:
            with contextlib.suppress(OSError):
                os.close(fd)  # closing the file drops its flock
        self._locks.clear()

    def __enter__(self) -> PortBlock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _lock_chunks(base: int, width: int) -> list[int] | None:
    """Lock every chunk of [base, base + width); None (nothing held) if one is taken."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    held: list[int] = []
    for chunk in range(base, base + width, CHUNK):
        fd = os.open(LOCK_DIR / f"{chunk}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            for other in held:
                os.close(other)
            return None
        held.append(fd)
    return held


def reserve_block(width: int) -> PortBlock:
    """A block of ``width`` free UDP ports no other stack on this machine holds."""
    if not 0 < width <= 65536 - FIRST:
        raise ValueError(f"a port block is 1..{65536 - FIRST} ports wide, not {width}")
    for base in _candidates(width):
        locks = _lock_chunks(base, width)
        if locks is None:
            continue
        if _bindable(base, width):
            return PortBlock(base, width, locks)
        for fd in locks:
            os.close(fd)
    raise RuntimeError(
        f"no free block of {width} UDP ports on 127.0.0.1: end the stacks that hold them "
        f"(their locks are in {LOCK_DIR})"
    )


def free_block(width: int) -> int:
    """A base port whose next ``width`` UDP ports are free now and held by no reserved block
    (not reserved itself: for a caller that binds them at once)."""
    with reserve_block(width) as block:
        return block.base
