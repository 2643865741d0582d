"""The plant contract (proto/README.md, "What a plant must do"), checked through Zenoh only.

Run against any implementation: see conftest.py (MICROVIB_CONFORMANCE_RIG/_CONNECT for a
plant that is already running, e.g. a hardware driver). On hardware, test_limits briefly
commands 1.2 x the peak force on one leg for 10 ms.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from microvib.proto import messages as m
from tests.conformance.harness import FS, Harness, S
from tests.conftest import wait_for

pytestmark = pytest.mark.integration
_last_epoch = [0]


def _fresh_epoch() -> int:
    """A new master session: epochs grow, on the controller's scale (ms since 1970)."""
    _last_epoch[0] = max(_last_epoch[0] + 1, time.time_ns() // 1_000_000)
    return _last_epoch[0]


def test_info_describes_a_usable_plant(plant: Harness) -> None:
    info = plant.info()
    assert info.schema == S and info.tick_rate_hz == FS
    assert info.watchdog_s > 0 and 0 < info.band_hz[0] < info.band_hz[1] <= FS / 2
    lim = info.limits
    assert lim.peak_force_n >= lim.continuous_force_n > 0 and lim.stroke_m > 0
    jac = np.frombuffer(info.jacobian, "<f8").reshape(6, 6)
    assert np.linalg.cond(jac) < 1e6
    np.testing.assert_allclose(np.linalg.norm(jac[:, :3], axis=1), 1.0, rtol=1e-9)
    rows = []
    for ch in info.channels:
        d, r = np.array(ch.direction), np.array(ch.position_m)
        assert abs(np.linalg.norm(d) - 1) < 1e-6 and ch.sensitivity_v_per_m_s2 > 0
        rows.append(np.hstack([d, np.cross(r, d)]))
    assert len(rows) >= 6 and np.linalg.matrix_rank(np.array(rows)) == 6
    assert "plant" in plant.obs.alive_services()


@pytest.mark.parametrize("block_ticks", [7, 50, 250])
def test_every_drive_block_gets_one_sensor_block(plant: Harness, block_ticks: int) -> None:
    info = plant.info()
    epoch, k0, n_blocks = _fresh_epoch(), 10_000 * block_ticks, 24
    rng = np.random.default_rng(block_ticks)
    blocks = [rng.uniform(-1, 1, (block_ticks, 6)) for _ in range(n_blocks)]
    answers = plant.run_blocks(epoch, k0, blocks)
    time.sleep(0.2)  # any duplicate would have arrived by now
    for n, b in enumerate(answers):
        assert len(plant.answers(b.k0, epoch)) == 1
        assert b.k0 == k0 + n * block_ticks and b.n_ticks == block_ticks
        assert b.n_channels == len(info.channels) and not b.free_running
        volts = np.frombuffer(b.volts, "<f8")
        assert volts.size == block_ticks * b.n_channels and np.all(np.isfinite(volts))
        if b.force_applied_n:
            assert len(b.force_applied_n) == 8 * 6 * block_ticks
    seqs = [b.seq for b in answers]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert not any(b.saturated_legs for b in answers)


def _watchdog_checks(plant: Harness, epoch: int, first: int, k_end: int, held_n: float) -> None:
    info = plant.info()
    wd = info.watchdog_s * FS
    fr = wait_for(lambda: [b for b in plant.since(first, epoch) if b.free_running
                           and b.k0 + b.n_ticks > k_end + 2 * wd + 0.05 * FS] or None,
                  10.0, "free-running sensor blocks past twice the watchdog time")
    free = [b for b in plant.since(first, epoch) if b.free_running]
    assert free and free[0].k0 == k_end, "free-running blocks continue the plant's clock"
    ks = [b.k0 for b in free]
    assert all(b.k0 + b.n_ticks == c for b, c in zip(free, ks[1:], strict=False))
    tripped = [b for b in free if b.watchdog_tripped]
    assert tripped and tripped[0].k0 <= k_end + wd + 2 * free[0].n_ticks
    assert not any(b.watchdog_tripped for b in free if b.k0 + b.n_ticks <= k_end + 0.9 * wd)
    last = fr[-1]
    if last.force_applied_n:  # forces ramped to zero within the watchdog time after the trip
        f = np.frombuffer(last.force_applied_n, "<f8").reshape(last.n_ticks, 6)
        assert np.abs(f).max() < 1e-3 * held_n
        early = [b for b in free if b.force_applied_n and b.k0 + b.n_ticks < k_end + 0.5 * wd]
        if early:
            f0 = np.frombuffer(early[0].force_applied_n, "<f8").reshape(-1, 6)
            assert np.abs(f0).max() > 0.5 * held_n  # held until the watchdog trips


def test_watchdog_ramps_down_when_realtime_drive_stops(plant: Harness) -> None:
    epoch, held = _fresh_epoch(), 2.0
    blocks = [np.full((50, 6), held) for _ in range(10)]
    first = plant.count()
    answers = plant.run_blocks(epoch, 0, blocks, realtime=True)
    k_end = answers[-1].k0 + answers[-1].n_ticks
    _watchdog_checks(plant, epoch, first, k_end, held)
    # the master comes back (same epoch, its clock ran on): applied again, watchdog clear
    k_back = max(b.k0 + b.n_ticks for b in plant.since(first, epoch))
    back = plant.run_blocks(epoch, k_back + 500, [np.zeros((50, 6))] * 3, realtime=True)
    assert not back[-1].watchdog_tripped and not back[-1].free_running


def test_watchdog_ramps_down_when_the_master_is_lost(plant: Harness) -> None:
    epoch, held = _fresh_epoch(), 1.5
    first = plant.count()
    answers = plant.run_blocks(epoch, 0, [np.full((100, 6), held) for _ in range(5)])
    time.sleep(0.3)  # fast pacing: an idle master holds time, the plant waits
    assert not [b for b in plant.since(first, epoch) if b.free_running]
    k_end = answers[-1].k0 + answers[-1].n_ticks
    plant.lose_master()
    try:
        _watchdog_checks(plant, epoch, first, k_end, held)
    finally:
        plant.become_master()
    # A block of that master's epoch after the trip was held up on the way: stale, whatever
    # its ticks; a master that resumes comes with a new epoch and is followed again.
    n = plant.count()
    k_plant = max(b.k0 + b.n_ticks for b in plant.since(first))
    for k0 in (k_end, k_plant + 1000):
        plant.drive(epoch, k0, np.full((50, 6), held))
    resumed = plant.run_blocks(_fresh_epoch(), 0, [np.zeros((50, 6))] * 2)
    assert not resumed[-1].watchdog_tripped and not resumed[-1].free_running
    assert not [b for b in plant.since(n) if not b.free_running and b.drive_epoch == epoch]


def test_saturation_is_limited_and_reported(plant: Harness) -> None:
    peak = plant.info().limits.peak_force_n
    f = np.zeros((50, 6))
    f[:, 1] = 1.2 * peak
    epoch = _fresh_epoch()
    b = plant.run_blocks(epoch, 0, [f, np.zeros((50, 6))])
    assert b[0].saturated_legs & (1 << 1) and not b[0].saturated_legs & ~(1 << 1)
    if b[0].force_applied_n:
        fa = np.frombuffer(b[0].force_applied_n, "<f8").reshape(50, 6)
        assert np.abs(fa).max() <= peak * (1 + 1e-9)
    assert b[1].saturated_legs == 0


def test_garbage_and_stale_blocks_are_counted_and_ignored(plant: Harness) -> None:
    epoch = _fresh_epoch()
    ok = plant.run_blocks(epoch, 0, [np.zeros((50, 6))] * 4)
    before = plant.status
    wait_for(lambda: plant.status is not None and plant.status is not before, 5.0,
             "plant/status")
    st0 = plant.status
    bad_schema = plant.codec.encode(m.DriveBlock(schema=S + 7, seq=0, epoch=epoch, k0=200,
                                                 n_ticks=50, force_n=bytes(8 * 300)))
    short = plant.codec.encode(m.DriveBlock(schema=S, seq=0, epoch=epoch, k0=200, n_ticks=50,
                                            force_n=bytes(8 * 299)))
    for payload in (np.random.default_rng(0).bytes(200), b"", bad_schema, short):
        plant.put_raw(payload)
    plant.drive(epoch, ok[1].k0, np.full((50, 6), 3.0))  # stale: already applied
    after = plant.run_blocks(epoch, 200, [np.zeros((50, 6))] * 2)  # still working
    assert after[0].k0 == 200
    assert len(plant.answers(ok[1].k0, epoch)) == 1  # the stale block got no answer
    key = plant.keys.drive
    wait_for(lambda: plant.status is not None and plant.status.decode_errors.get(key, 0)
             >= st0.decode_errors.get(key, 0) + 4, 5.0, "decode errors counted in status")
    wait_for(lambda: plant.status is not None
             and plant.status.stale_dropped >= st0.stale_dropped + 1, 5.0,
             "stale block counted in status")
    # a new epoch (restarted controller) resynchronises the plant's clock to its k0
    restarted = _fresh_epoch()
    again = plant.run_blocks(restarted, 0, [np.zeros((50, 6))])
    assert again[0].k0 == 0 and again[0].drive_epoch == restarted
