"""The plant contract (proto/README.md, "What a plant must do"), checked through Zenoh only.

Run against any implementation: see conftest.py (MICROVIB_CONFORMANCE_RIG/_CONNECT for a
plant that is already running, e.g. a hardware driver; `--realtime` for the hardware
profile). On hardware, test_saturation briefly commands 1.2 x the peak force on one leg for
10 ms and test_sampling_order a 0.2 ms pulse of half the peak force. The rules themselves
are in checks.py; each failure names its rule.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from microvib.proto import messages as m
from tests.conformance import checks as c
from tests.conformance.harness import FS, Harness
from tests.conftest import wait_for

pytestmark = pytest.mark.integration


def test_info_describes_a_usable_plant(plant: Harness) -> None:
    info = plant.info()
    assert info.schema == m.SCHEMA_VERSION and info.tick_rate_hz == FS
    assert info.watchdog_s > 0 and 0 < info.band_hz[0] < info.band_hz[1] <= FS / 2
    lim = info.limits
    assert lim.peak_force_n >= lim.continuous_force_n > 0 and lim.stroke_m > 0
    jac = info.jacobian_array()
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
    c.one_answer_per_block(plant, block_ticks)


def test_sensors_respond_through_the_declared_geometry(plant: Harness) -> None:
    c.sensor_response(plant)


def test_sampling_order(plant: Harness) -> None:
    c.sampling_order(plant)


def test_gap_ticks_are_published_free_running(plant: Harness) -> None:
    c.gap_is_stepped(plant)


def test_watchdog_ramps_down_when_realtime_drive_stops(plant: Harness) -> None:
    c.realtime_stop(plant)


def test_watchdog_ramps_down_when_the_master_is_lost(plant: Harness) -> None:
    c.master_lost(plant)


def test_saturation_is_limited_and_reported(plant: Harness) -> None:
    peak = plant.info().limits.peak_force_n
    f = np.zeros((50, 6))
    f[:, 1] = 1.2 * peak
    b = plant.run_blocks(c.fresh_epoch(), 0, [f, np.zeros((50, 6))])
    c.rule("saturation", b[0].saturated_legs & (1 << 1) and not b[0].saturated_legs & ~(1 << 1),
           f"saturated_legs {b[0].saturated_legs:#x} for 1.2 x peak on leg 2")
    if b[0].force_applied_n:
        fa = b[0].force_applied_n_array()
        c.rule("saturation", np.abs(fa).max() <= peak * (1 + 1e-9), "force above the peak")
    c.rule("saturation", b[1].saturated_legs == 0, "saturation flag stuck")


def test_garbage_and_stale_blocks_are_counted_and_ignored(plant: Harness) -> None:
    epoch = c.fresh_epoch()
    ok = plant.run_blocks(epoch, 0, [np.zeros((50, 6))] * 4)
    before = plant.status
    wait_for(lambda: plant.status is not None and plant.status is not before, 5.0,
             "plant/status")
    st0 = plant.status
    bad_schema = plant.codec.encode(m.DriveBlock(schema=m.SCHEMA_VERSION + 7, seq=0,
                                                 epoch=epoch, k0=200, n_ticks=50,
                                                 force_n=bytes(8 * 300)))
    short = plant.codec.encode(m.DriveBlock(seq=0, epoch=epoch, k0=200, n_ticks=50,
                                            force_n=bytes(8 * 299)))
    for payload in (np.random.default_rng(0).bytes(200), b"", bad_schema, short):
        plant.put_raw(payload)
    plant.drive(epoch, ok[1].k0, np.full((50, 6), 3.0))  # stale: already applied
    # still working (in realtime the plant free-ran meanwhile: continue ahead of it)
    k_next = max(b.k0 + b.n_ticks for b in plant.since(0, epoch)) + 100 if plant.realtime \
        else 200
    after = plant.run_blocks(epoch, k_next, [np.zeros((50, 6))] * 2)
    assert after[0].k0 == k_next
    c.rule("stale", len(plant.answers(ok[1].k0, epoch)) == 1, "a stale block was answered")
    key = plant.keys.drive
    wait_for(lambda: plant.status is not None and plant.status.decode_errors.get(key, 0)
             >= st0.decode_errors.get(key, 0) + 4, 5.0, "decode errors counted in status")
    wait_for(lambda: plant.status is not None
             and plant.status.stale_dropped >= st0.stale_dropped + 1, 5.0,
             "stale block counted in status")
    # a new epoch (restarted controller) resynchronises the plant's clock to its k0
    restarted = c.fresh_epoch()
    again = plant.run_blocks(restarted, 0, [np.zeros((50, 6))])
    assert again[0].k0 == 0 and again[0].drive_epoch == restarted


def test_fast_blocks_refused_in_the_realtime_profile(plant: Harness) -> None:
    if not plant.realtime:
        pytest.skip("realtime profile only (--realtime)")
    c.refuses_fast_blocks(plant)


def test_endstops_are_flagged_and_reported(plant: Harness) -> None:
    # On hardware a push into the end stops is for a rig set up for it: on request only.
    if plant.realtime and os.environ.get("MICROVIB_CONFORMANCE_ENDSTOPS", "") != "1":
        pytest.skip("realtime profile: end stops provoked only with "
                    "MICROVIB_CONFORMANCE_ENDSTOPS=1")
    c.endstops(plant)


def test_events_are_documented(plant: Harness) -> None:
    time.sleep(0.2)  # the last test's events
    c.events_are_documented(plant)
