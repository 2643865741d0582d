"""The plant's per-block core (driver/core.py), without zenoh: decoded drive blocks in,
sensor blocks and events out, by the rules of rules.py."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal

from microvib.driver.core import DriverConfig, PlantCore, Step
from microvib.driver.rules import EVENT_FIELDS
from microvib.plant_sim.shell.minimal_plant import FreeBody
from microvib.proto import messages as m

B = 50


class _Recorder(FreeBody):
    """The minimal plant, keeping the commands it was stepped with and their tick labels."""

    def __init__(self, endstop_at: int | None = None) -> None:
        super().__init__()
        self.calls: list[tuple[int, np.ndarray]] = []
        self.endstop_at = endstop_at

    def step_at(self, k0: int, force_n: np.ndarray) -> Step:
        self.calls.append((k0, force_n.copy()))
        res = self.step(force_n)
        hit = self.endstop_at is not None and k0 <= self.endstop_at < k0 + len(force_n)
        return Step(res.volts, res.force_applied_n, 0b100 if hit else 0)


def _core(cfg: DriverConfig | None = None, **kw: object) -> tuple[PlantCore, _Recorder]:
    dev = _Recorder(**kw)  # type: ignore[arg-type]
    return PlantCore(dev, dev.describe(), cfg or DriverConfig()), dev


def _block(k0: int, force: float = 1.0, epoch: int = 7, realtime: bool = False,
           n: int = B) -> m.DriveBlock:
    return m.DriveBlock.of(seq=0, epoch=epoch, k0=k0, force_n=np.full((n, 6), force),
                           realtime=realtime)


def _sensors(out: list[object]) -> list[m.SensorBlock]:
    return [o for o in out if isinstance(o, m.SensorBlock)]


def _kinds(out: list[object]) -> list[str]:
    return [o.kind for o in out if isinstance(o, m.Event)]


def test_blocks_answered_at_the_ticks_with_resync_stale_and_gap_fill() -> None:
    core, dev = _core()
    first = core.on_drive(_block(1000))
    assert first.driven and _kinds(first.out) == ["resync"]
    assert [(b.k0, b.n_ticks, b.free_running) for b in _sensors(first.out)] == [(1000, B, False)]
    assert _kinds(core.on_drive(_block(1000)).out) == ["stale_dropped"]  # applied already
    gap = core.on_drive(_block(1000 + 3 * B, force=2.0))
    assert _kinds(gap.out) == ["gap"]
    assert [(b.k0, b.free_running) for b in _sensors(gap.out)] == [
        (1050, True), (1100, True), (1150, False)]
    assert [k0 for k0, _ in dev.calls] == [1000, 1050, 1100, 1150]
    assert_array_equal(dev.calls[1][1], np.ones((B, 6)))  # the held command (not tripped yet)
    assert [b.seq for b in _sensors(gap.out)] == [1, 2, 3]
    st = core.status({"k": 1}, "zid")
    assert (st.k, st.blocks_in, st.stale_dropped, st.session) == (1200, 3, 1, "zid")


def test_watchdog_trip_ramp_and_clear_events_and_no_stale_force_after_a_trip() -> None:
    core, dev = _core()
    core.on_drive(_block(0, force=4.0))
    out = core.free_run(round(0.1 * m.TICK_RATE_HZ))  # 100 ms without drive
    blocks = _sensors(out)
    assert "watchdog_tripped" in _kinds(out) and blocks[-1].watchdog_tripped
    applied = blocks[-1].force_applied_n_array()
    assert np.all(applied[-1] == 0.0)  # ramped to zero within 100 ms of the last fresh tick
    late = core.on_drive(_block(B, force=9.0))  # same epoch, held up on the way: stale
    assert _kinds(late.out) == ["stale_dropped"] and not _sensors(late.out)
    assert all(not np.any(f == 9.0) for _, f in dev.calls)
    back = core.on_drive(_block(10_000, force=1.0, epoch=8))
    assert _kinds(back.out) == ["resync", "watchdog_cleared"]


def test_limits_endstops_and_refusals_are_events_with_their_fields() -> None:
    core, _ = _core(DriverConfig(max_block_ticks=100), endstop_at=70)
    out = core.on_drive(_block(0, force=1e3)).out + core.on_drive(_block(B)).out
    out += core.on_drive(_block(2 * B, n=200)).out
    assert _kinds(out) == ["resync", "saturation", "endstop", "refused"]
    sat = _sensors(out)[0]
    assert sat.saturated_legs == 0x3F and np.abs(sat.force_applied_n_array()).max() == core.peak_n
    assert _sensors(out)[1].endstop_legs == 0b100 and core.status({}).endstop_legs == 0b100
    for ev in out:
        if isinstance(ev, m.Event):
            severity, keys = EVENT_FIELDS[ev.kind]
            assert ev.severity == severity and set(keys) <= set(ev.data), ev


def test_a_realtime_plant_refuses_fast_blocks_once_per_epoch() -> None:
    core, dev = _core(DriverConfig(pacing="realtime"))
    a, b = core.on_drive(_block(0)), core.on_drive(_block(B))
    assert not a.driven and _kinds(a.out) == ["pacing_refused"] and b.out == []
    assert not dev.calls and core.keeper.stale == 2
    assert _kinds(core.on_drive(_block(0, epoch=9)).out) == ["pacing_refused"]
    assert _sensors(core.on_drive(_block(0, epoch=9, realtime=True)).out)


def test_free_running_needs_a_first_block_and_an_absent_or_realtime_master() -> None:
    core, _ = _core()
    assert not core.wants_free_run(1.0, controller_alive=False)  # no clock yet
    core.on_drive(_block(0))
    assert not core.wants_free_run(0.01, controller_alive=False)  # within the grace
    assert not core.wants_free_run(1.0, controller_alive=True)    # fast: an idle master
    assert core.wants_free_run(1.0, controller_alive=False)
    core.on_drive(_block(B, realtime=True))
    assert core.wants_free_run(1.0, controller_alive=True)       # realtime blocks stopped
