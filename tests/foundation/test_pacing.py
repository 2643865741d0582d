"""Realtime pacing on a fake clock: absolute deadlines, small lateness caught up, a long
stall slipped (no burst of missed blocks), lateness and exceeds counted."""

from __future__ import annotations

import pytest

from microvib.controller.shell import pacing
from microvib.controller.shell.pacing import RealtimeClock, TaskStats
from microvib.proto import realtime


class FakeTime:
    """perf_counter that only moves when the code under test sleeps, or when we say so."""

    def __init__(self) -> None:
        self.now = 100.0

    def perf_counter(self) -> float:
        self.now += 1e-7  # a spin loop must end
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> tuple[FakeTime, RealtimeClock, TaskStats]:
    fake = FakeTime()
    monkeypatch.setattr(pacing, "time", fake)
    monkeypatch.setattr(realtime, "time", fake)  # the deadline sleeper's clock
    stats = TaskStats(window=64)
    return fake, RealtimeClock(1e-3, stats, slip_s=0.02), stats


def _block(fake: FakeTime, rt: RealtimeClock, n: int, work_s: float = 1e-4) -> float:
    released = rt.release(n)
    fake.now += work_s
    rt.finished(n, released)
    return released


def test_blocks_leave_on_absolute_deadlines_and_small_lateness_is_caught_up(clock) -> None:
    fake, rt, stats = clock
    t0 = rt.t0
    for n in range(5):
        assert _block(fake, rt, n) == pytest.approx(t0 + n * 1e-3, abs=1e-6)
    fake.now += 0.005  # a 5 ms hiccup: blocks 5-9 are due already, caught up at once
    late = [_block(fake, rt, n) for n in range(5, 12)]
    assert late[0] - (t0 + 5e-3) == pytest.approx(0.0041, abs=2e-4)
    assert late[-1] == pytest.approx(t0 + 11e-3, abs=1e-6)  # back on the original grid
    assert stats.slip_count == 0 and stats.exceed_count > 0


def test_a_long_stall_moves_the_deadlines_on_instead_of_a_burst(clock) -> None:
    fake, rt, stats = clock
    for n in range(3):
        _block(fake, rt, n)
    fake.now += 0.05  # the host took the CPU away for 50 ms
    released = _block(fake, rt, 3)
    assert stats.slip_count == 1 and stats.slipped_s == pytest.approx(0.0491, abs=5e-4)
    assert stats.lateness_max_us == pytest.approx(49_100, abs=500)  # the stall is reported
    nxt = _block(fake, rt, 4)
    assert nxt - released == pytest.approx(1e-3, abs=1e-6)  # one period later, no burst
    info = stats.info()
    assert info.slip_count == 1 and info.slipped_ms == pytest.approx(49.1, abs=0.5)


class OvershootTime(FakeTime):
    """A sleep that wakes `overshoot_s` late, as time.sleep does on a real host."""

    def __init__(self, overshoot_s: float) -> None:
        super().__init__()
        self.overshoot_s = overshoot_s

    def sleep(self, s: float) -> None:
        self.now += s + self.overshoot_s


@pytest.mark.parametrize(("overshoot_us", "margin_us", "late_us"),
                         [(40.0, 50.0, 0.0), (5.0, 20.0, 0.0), (300.0, 200.0, 100.0)])
def test_the_spin_margin_follows_the_sleep_overshoot(monkeypatch: pytest.MonkeyPatch,
                                                     overshoot_us: float, margin_us: float,
                                                     late_us: float) -> None:
    fake = OvershootTime(overshoot_us * 1e-6)
    monkeypatch.setattr(realtime, "time", fake)
    sleeper = realtime.DeadlineSleeper(min_margin_s=20e-6, max_margin_s=200e-6)
    assert sleeper.margin_s == pytest.approx(200e-6)  # before anything was measured
    for n in range(1, 1000):
        deadline = 100.0 + n * 1e-3
        woke = sleeper.until(deadline)
        assert woke >= deadline
    # a constant overshoot: the margin settles on it (+10 us), within its bounds; an
    # overshoot beyond the largest margin makes the wake-up late by the difference
    assert sleeper.margin_s * 1e6 == pytest.approx(margin_us, abs=0.5)
    assert (woke - deadline) * 1e6 == pytest.approx(late_us, abs=0.5)
