"""The soak's start-up waits for its airframes on a busy machine, and says what is missing."""

from __future__ import annotations

from ocu.soak.harness import HEARD_CAP_S, HEARD_STALL_S, wait_heard


class Slow:
    """A simulated clock; ``heard(t)`` airframes are heard by time t."""

    def __init__(self, every_s: float, want: int, stop_at: int | None = None) -> None:
        self.t, self.every_s, self.want, self.stop_at = 0.0, every_s, want, stop_at

    def clock(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt

    def count(self) -> int:
        got = min(self.want, int(self.t // self.every_s))
        return got if self.stop_at is None else min(got, self.stop_at)


def test_a_slow_start_that_keeps_coming_up_is_waited_for() -> None:
    """100 agents heard one every 2 s take 200 s: far past the old 30 s, never stalled."""
    s = Slow(2.0, 100)
    assert wait_heard(s.count, 100, clock=s.clock, sleep=s.sleep) is None
    assert 200.0 <= s.t < 201.0


def test_a_start_that_stalls_fails_with_what_it_heard() -> None:
    s = Slow(1.0, 100, stop_at=88)
    said = wait_heard(s.count, 100, clock=s.clock, sleep=s.sleep)
    assert said is not None and "heard 88 of 100 airframes" in said
    assert 88.0 + HEARD_STALL_S <= s.t < 88.0 + HEARD_STALL_S + 1.0  # the stall, not sooner


def test_a_start_that_trickles_forever_ends_at_the_cap() -> None:
    s = Slow(HEARD_STALL_S / 2, 10_000)
    said = wait_heard(s.count, 10_000, clock=s.clock, sleep=s.sleep)
    assert said is not None and HEARD_CAP_S <= s.t < HEARD_CAP_S + 1.0
