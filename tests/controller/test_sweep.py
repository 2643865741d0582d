"""The sweep source (controller/core/sweep.py) and its tracking filter (tracking.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from microvib.controller.core.frf import Frf
from microvib.controller.core.sweep import Sweep, SweepConfig
from microvib.controller.core.sweep_math import band_status, inverse_table, scaled_inverse
from microvib.controller.core.sweep_points import Block, BlockRing
from microvib.controller.core.sweep_profile import ModeZones, notched_bands
from microvib.controller.core.tracking import Tracker, block_stats, solve_sums

FS = 5000


def _ref(amp_si: float) -> object:
    return lambda f: np.tile(np.array([amp_si, 0, 0, 0, 0, 0], complex), (len(f), 1))


def config(passes: list[tuple[float, float]] = [(10.0, 40.0)], pass_s: float = 4.0,  # noqa: B006
           log: bool = True, limit: object = None, **kw: object) -> SweepConfig:
    grid = np.geomspace(1.0, 1000.0, 200)
    kw = {"settle_ticks": 500, **kw}
    return SweepConfig(fs=FS, passes=passes, pass_ticks=round(pass_s * FS), log=log,
                       ramp_ticks=1000, grid_hz=grid,
                       h_inv=np.tile(np.eye(6, dtype=complex), (len(grid), 1, 1)),
                       reference=_ref(1.0), force_limit=limit,  # type: ignore[arg-type]
                       jacobian=np.eye(6), stroke_m=1.0, speed_m_s=10.0, axes=[0], **kw)


def synth(sw: Sweep, block: int, n_ticks: int) -> np.ndarray:
    out = np.zeros((n_ticks, 6))
    sw.begin(0)
    for k0 in range(0, n_ticks, block):
        buf = np.zeros((min(block, n_ticks - k0), 6))
        sw.add(k0, buf)
        out[k0:k0 + len(buf)] = buf
    return out


def analytic_phase(cfg: SweepConfig, k: np.ndarray) -> np.ndarray:
    """2 pi times the integral of the nominal frequency law, sampled at ticks k."""
    f0, f1 = cfg.passes[0]
    t0 = (cfg.ramp_ticks + cfg.settle_ticks) / FS
    t = k / FS
    big_t = cfg.pass_ticks / FS
    rate = math.log(f1 / f0) / big_t
    before = 2 * np.pi * f0 * np.minimum(t, t0)
    inside = np.clip(t - t0, 0, big_t)
    during = 2 * np.pi * f0 * (np.exp(rate * inside) - 1) / rate
    after = 2 * np.pi * f1 * np.clip(t - t0 - big_t, 0, None)
    out: np.ndarray = before + during + after
    return out


def test_frequency_law_and_continuous_phase_whatever_the_block() -> None:
    cfg = config()
    n = cfg.total_ticks
    big = synth(Sweep(cfg), 250, n)[:, 0]
    small = synth(Sweep(cfg), 5, n)[:, 0]
    np.testing.assert_allclose(big, small, atol=1e-12)  # blocks do not matter
    sw = Sweep(cfg)
    sw.begin(0)
    k = np.arange(n)
    f, a, idx = sw.nominal(k)
    start = cfg.ramp_ticks + cfg.settle_ticks
    assert f[start] == pytest.approx(10.0) and f[start + cfg.pass_ticks - 1] == pytest.approx(
        40.0, rel=1e-3)
    assert idx[start - 1] == -1 and idx[start] == 0 and idx[start + cfg.pass_ticks] == -1
    # the drive is a |cos| of the integrated phase to within the discrete sum's error
    ideal = a * np.cos(analytic_phase(cfg, k))
    steady = (k > cfg.ramp_ticks) & (k < n - cfg.ramp_ticks)
    assert np.max(np.abs(big[steady] - ideal[steady])) < 2e-2
    # no step anywhere: tick-to-tick change bounded by the largest frequency's slope
    assert np.max(np.abs(np.diff(big))) <= 2 * np.pi * 40.0 / FS * 1.01


def test_cancel_freezes_the_frequency_and_ramps_down() -> None:
    cfg = config()
    sw = Sweep(cfg)
    sw.begin(0)
    k_c = cfg.ramp_ticks + cfg.settle_ticks + 5000
    buf = np.zeros((k_c, 6))
    sw.add(0, buf)
    f_c = float(sw.nominal(np.array([k_c]))[0][0])
    sw.cancel(k_c, 500)
    f, a, idx = sw.timeline(np.arange(k_c, k_c + 600))
    assert np.all(f == f_c) and np.all(idx == -1)
    assert a[0] == pytest.approx(1.0) and a[250] == pytest.approx(0.5) and a[500] == 0.0
    assert not sw.idle(k_c + 499) and sw.idle(k_c + 500)


def test_notching_caps_every_leg_at_the_limit() -> None:
    cfg = config(limit=lambda f: np.full(len(f), 0.4))
    out = synth(Sweep(cfg), 250, cfg.total_ticks)
    assert np.max(np.abs(out)) <= 0.4 * (1 + 1e-9)
    sw = Sweep(cfg)
    legs, ref, notch, _ = sw.command(20.0)
    assert notch == pytest.approx(0.4) and np.abs(legs).max() == pytest.approx(0.4)
    assert abs(ref[0]) == pytest.approx(0.4)


def chirp(f0: float, f1: float, n: int, amp: complex, noise: float, seed: int
          ) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / FS
    phi = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / t[-1] * t**2)
    rng = np.random.default_rng(seed)
    x = (amp * np.exp(1j * phi)).real + noise * rng.standard_normal(n)
    return phi, x


def test_tracking_filter_recovers_a_low_frequency_chirp_without_the_image() -> None:
    amp = 2.0 * np.exp(0.7j)
    phi, x = chirp(5.0, 5.2, 6000, amp, 0.0, 1)
    tr = Tracker(20_000)
    for k0 in range(0, 6000, 250):
        sl = slice(k0, k0 + 250)
        tr.push(block_stats(k0, np.cos(phi[sl]), np.sin(phi[sl]), x[sl, None]))
    est = tr.estimate(1250)  # a quarter of a second: about one period at 5 Hz
    assert est is not None
    assert abs(est.phasor[0] - amp) < 1e-9
    # the naive demodulation (mean of 2 x e^{-j phi}) leaves the 2 f image in
    naive = np.mean(2 * x[-1250:] * np.exp(-1j * phi[-1250:]))
    assert abs(naive - amp) > 0.05


def test_tracking_filter_uncertainty_matches_its_scatter() -> None:
    amp, noise = 1.0 + 0j, 0.05
    errs, us = [], []
    for seed in range(200):
        phi, x = chirp(50.0, 52.0, 1000, amp, noise, seed)
        tr = Tracker(5000)
        tr.push(block_stats(0, np.cos(phi), np.sin(phi), x[:, None]))
        est = tr.estimate(1000)
        assert est is not None
        errs.append(abs(est.phasor[0]) - 1.0)
        us.append(est.u[0])
    assert np.std(errs) == pytest.approx(np.mean(us), rel=0.15)


def test_a_gap_restarts_the_window() -> None:
    tr = Tracker(5000)
    ones = np.ones(250)
    tr.push(block_stats(0, ones, 0 * ones, np.ones((250, 1))))
    tr.push(block_stats(500, ones, 0 * ones, np.ones((250, 1))))
    assert tr.estimate(400) is None


def test_the_ring_tracker_fits_the_newest_window_of_blocks_of_any_size() -> None:
    """Blocks of 1 to 37 ticks through a ring that wraps many times, with a gap: every
    estimate is the direct fit of the newest blocks covering the window (after the gap,
    of the blocks since it), and the ring never holds more than max_ticks of them."""
    rng = np.random.default_rng(3)
    tr = Tracker(400)
    k0, blocks, since_gap = 0, [], 0
    for i in range(3000):
        n = int(rng.integers(1, 38))
        if i == 1700:
            k0 += 50  # lost ticks: the window starts again after them
            since_gap = len(blocks)
        phi = rng.uniform(0, 2 * np.pi, n)
        x = rng.standard_normal((n, 2))
        st = block_stats(k0, np.cos(phi), np.sin(phi), x)
        assert tr.push(st) == i and tr.slot(i) == i % tr.cap
        blocks.append(st)
        k0 += n
        held = sum(b.n for b in blocks[tr.lo:])
        assert held - blocks[tr.lo].n < 400 and tr.hi - tr.lo <= tr.cap - 1
        if i % 7:
            continue
        est = tr.estimate(300)
        newest = blocks[since_gap:]
        covered = np.cumsum([b.n for b in reversed(newest)])
        if covered[-1] < 300:
            assert est is None
            continue
        j = len(newest) - 1 - int(np.searchsorted(covered, 300))
        win = newest[j:]
        assert est is not None and (est.first, est.end) == (since_gap + j, i + 1)
        assert (est.ka, est.kb) == (win[0].k0, k0)
        want = solve_sums(sum(b.gram for b in win), sum(b.xty for b in win),
                          sum(b.xx for b in win), sum(b.n for b in win))
        np.testing.assert_allclose(est.phasor, want[0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(est.u, want[1], rtol=1e-7)


def test_the_drive_table_interpolates_as_np_interp_and_is_kept_per_frf() -> None:
    """The table on a grid, all 36 terms at once, equals np.interp of each term of
    w^2 H^-1 (end values beyond the lines); the FRF keeps the SVDs for the next Start."""
    rng = np.random.default_rng(5)
    lines = np.sort(rng.uniform(5.0, 300.0, 40))
    h = rng.standard_normal((40, 6, 6)) + 1j * rng.standard_normal((40, 6, 6)) + 4 * np.eye(6)
    grid = np.geomspace(3.0, 400.0, 500)  # beyond both ends too
    f, g = scaled_inverse(lines[::-1], h[::-1], 1e3)  # any order in
    want = np.empty((len(grid), 36), complex)
    for j in range(36):
        col = g.reshape(40, 36)[:, j]
        want[:, j] = np.interp(grid, f, col.real) + 1j * np.interp(grid, f, col.imag)
    want = want.reshape(-1, 6, 6) / ((2 * np.pi * grid) ** 2)[:, None, None]
    np.testing.assert_allclose(inverse_table(lines, h, grid, 1e3), want, rtol=1e-12,
                               atol=1e-15)
    frf = Frf(lines, h, "multisine")
    first = frf.scaled_inverse(1e3)
    assert frf.scaled_inverse(1e3) is first and frf.scaled_inverse(10.0) is not first
    np.testing.assert_array_equal(first[1], g)


PASSES = [-1, -1, 0, 0, 1, 1, 0, 1, 1, 2, 2, 2]


def test_a_windows_records_reduce_as_their_blocks_weighted_by_ticks() -> None:
    rng = np.random.default_rng(4)
    ring = BlockRing(8)
    recs = []
    for i in range(12):  # wraps: slots 4..11 hold the last eight
        n = int(rng.integers(5, 50))
        c6 = rng.standard_normal(6) + 1j * rng.standard_normal(6)
        b = Block(i, np.ones(n), np.zeros(n), float(rng.uniform(5, 9)), float(rng.uniform()),
                  c6, rng.uniform(1, 2, 6), i, PASSES[i], rng.uniform(0, 9, 6),
                  float(rng.uniform()), 2 * c6)
        ring.put(i % 8, b)
        recs.append(b)
    win = recs[6:12]
    v = ring.view(np.arange(6, 12) % 8)
    w = np.array([len(b.cos) for b in win], float)
    assert v.n == w.sum() and v.oldest_version == 6 and v.last_pass == 2
    assert v.f_hz == pytest.approx(np.average([b.f_hz for b in win], weights=w))
    assert (v.f_lo_hz, v.f_hi_hz) == (min(b.f_hz for b in win), max(b.f_hz for b in win))
    assert v.a_min == min(b.a_min for b in win)
    for got, key in ((v.ref, "ref"), (v.scale, "scale"), (v.corr, "corr")):
        np.testing.assert_allclose(got, np.average([getattr(b, key) for b in win], axis=0,
                                                   weights=w))
    assert v.notch == pytest.approx(np.average([b.notch for b in win], weights=w))
    np.testing.assert_array_equal(v.force_n, np.max([b.force_n for b in win], axis=0))
    assert not v.passes_ok  # passes 0, 1, 1, 2, 2, 2: pass 0 is two before the newest's
    assert ring.view(np.arange(7, 12) % 8).passes_ok is True


@pytest.mark.parametrize(("amp", "u", "status"), [
    (1.0, 0.001, "pass"), (1.2, 0.001, "alarm"), (1.5, 0.001, "abort"),
    (1.2, 0.05, "uncertain"), (0.5, 0.001, "abort"), (0.88, 0.001, "alarm")])
def test_bands_in_db_with_coverage(amp: float, u: float, status: str) -> None:
    assert band_status(amp, u, 1.0, 1.0, 3.0) == status


def test_notched_bands_and_mode_zones() -> None:
    f = np.array([5.0, 6.0, 7.0, 8.0, 9.0, 10.0])
    notch = np.array([1.0, 0.5, 0.25, 1.0, 0.9, 1.0])
    bands = notched_bands(f, notch)
    assert [(b["lo_hz"], b["hi_hz"]) for b in bands] == [(6.0, 7.0), (9.0, 9.0)]
    assert bands[0]["depth_db"] == pytest.approx(20 * math.log10(0.25))
    zones = ModeZones(np.array([10.0]), np.array([0.05]))
    np.testing.assert_array_equal(zones.near(np.array([7.4, 7.6, 12.5, 12.6])),
                                  [False, True, True, False])


def test_closed_loop_on_a_wrong_gain_converges_and_stays_out_of_the_noise() -> None:
    """A plant 30 % more sensitive than the table: the loop removes the error during the
    settle; a correction inside the noise is not made (updates stop)."""
    cfg = config(settle_ticks=40_000, compression=0.5)
    sw = Sweep(cfg)
    sw.begin(0)
    gain = 1.3
    rng = np.random.default_rng(3)
    for k0 in range(0, cfg.total_ticks, 250):
        out = np.zeros((250, 6))
        sw.add(k0, out)
        accel = gain * out + 1e-4 * rng.standard_normal(out.shape)
        sw.feed(k0, accel)
    dev = [20 * math.log10(abs(p.phasor[0]) / abs(p.ref[0])) for p in sw.points]
    assert sw.points and max(abs(d) for d in dev) < 0.05
    assert 3 <= sw.updates < 200
    assert sw.c[0].real == pytest.approx(1 / gain - 1, abs=0.01)


def test_a_cross_axis_beyond_its_stated_level_is_an_alarm_once_per_pass() -> None:
    """A plant that puts 20 % of x into y (-14 dB) against a -20 dB stated level."""
    cfg = config(cross_alarm_db=-20.0)
    sw = Sweep(cfg)
    sw.begin(0)
    mix = np.eye(6)
    mix[1, 0] = 0.2
    for k0 in range(0, cfg.total_ticks, 250):
        out = np.zeros((250, 6))
        sw.add(k0, out)
        sw.feed(k0, out @ mix.T)
    assert len(sw.alarms) == 1 and sw.alarms[0].startswith("cross axis y")
    assert "-14.0 dB" in sw.alarms[0] and not sw.abort_cause
