"""Port blocks: two stand-in stacks starting at once never take the same ports."""

from __future__ import annotations

import socket
import subprocess
import sys

from ocu.ports import CHUNK, ephemeral_range, free_block, reserve_block


def _span(base: int, width: int) -> set[int]:
    return set(range(base, base + width))


def test_blocks_reserved_at_once_are_disjoint_and_below_the_ephemeral_range() -> None:
    blocks = [reserve_block(120) for _ in range(4)]
    try:
        spans = [_span(b.base, b.width) for b in blocks]
        for i, a in enumerate(spans):
            for b in spans[i + 1 :]:
                assert not a & b
        lo, _ = ephemeral_range()
        assert all(b.base % CHUNK == 0 and b.base + b.width <= lo for b in blocks)
        # free_block (check only, for a caller that binds at once) skips reserved blocks too
        assert not _span(free_block(10), 10) & set().union(*spans)
    finally:
        for b in blocks:
            b.release()


def test_a_block_another_process_holds_is_skipped_until_that_process_ends() -> None:
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys; from ocu.ports import reserve_block; b = reserve_block(100); "
         "print(b.base, flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert holder.stdout is not None and holder.stdin is not None
    try:
        held = int(holder.stdout.readline())
        with reserve_block(100) as mine:
            assert not _span(mine.base, 100) & _span(held, 100)
    finally:
        holder.stdin.close()  # it ends: the kernel drops its locks
        holder.wait(timeout=30)
    with reserve_block(100) as again:
        assert again.base <= held  # the lowest free block is free again


def test_a_block_whose_port_is_bound_by_anyone_is_not_given() -> None:
    first = reserve_block(CHUNK)
    base = first.base
    first.release()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", base + 3))  # not ours to reserve: in use
        with reserve_block(CHUNK) as b:
            assert base + 3 not in _span(b.base, b.width)
