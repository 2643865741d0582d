"""proto.selfcal: the in-situ calibration of a sensor set from its redundancy (synthetic
readings of known misaligned sets; the lab case is in tests/verification)."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.plant_sim.rig_file import load_rig
from microvib.proto import estimation as est
from microvib.proto import selfcal as sc

TOL = 0.005  # the paper rig's certificate: 5 mrad, 0.5 %
NOISE_M_S2 = 2.5e-4  # per sample: 5e-6 (m/s^2)/sqrt(Hz) at 5 kHz


def paper_set() -> tuple[np.ndarray, np.ndarray]:
    chans = load_rig("paper").channels()
    return (np.array([c[1] for c in chans], float), np.array([c[2] for c in chans], float))


def readings(pos: np.ndarray, d: np.ndarray, params: np.ndarray, seed: int,
             n_ticks: int = 60_000) -> np.ndarray:
    """(n_ticks, C) nominal-calibrated channels of a set whose true parameters are
    `params`, moved on all six DOF (0.05 m/s^2, 0.5 rad/s^2 RMS) with white noise."""
    rng = np.random.default_rng(seed)
    g_true = est.geometry_matrix(pos, d) + np.einsum("p,pna->na", params,
                                                     sc.parameter_rows(pos, d))
    q = rng.standard_normal((n_ticks, 6)) * np.array([0.05] * 3 + [0.5] * 3)
    return q @ g_true.T + NOISE_M_S2 * rng.standard_normal((n_ticks, len(pos)))


def calibrate(pos: np.ndarray, d: np.ndarray, params: np.ndarray, seed: int
              ) -> tuple[sc.SensorCalibration, np.ndarray]:
    prior = sc.prior_std(np.full(len(pos), TOL), np.full(len(pos), TOL))
    moments = sc.ChannelMoments.empty(len(pos))
    moments.add(readings(pos, d, params, seed))
    return sc.estimate(moments, pos, d, np.ones(len(pos)), prior), prior


def delta(pos: np.ndarray, d: np.ndarray, params: np.ndarray,
          cal: sc.SensorCalibration | None) -> np.ndarray:
    """(6, 6) the reported 6-DOF error per unit motion of the true set `params`, with the
    nominal reduction (cal None) or the calibrated one."""
    g_true = est.geometry_matrix(pos, d) + np.einsum("p,pna->na", params,
                                                     sc.parameter_rows(pos, d))
    if cal is None:
        p = est.reduction_matrix(pos, d, np.ones(len(pos)))
    else:
        p = est.reduction_matrix(pos, cal.directions(d), np.ones(len(pos)))
        p = p / (1.0 + cal.params[0::3])[None, :]
    result: np.ndarray = p @ g_true - np.eye(6)
    return result


def test_the_paper_layout_leaves_seven_combinations_unobservable() -> None:
    pos, d = paper_set()
    prior = sc.prior_std(np.full(12, TOL), np.full(12, TOL))
    obs = sc.observability(pos, d, np.ones(12), prior)
    assert (obs.n_params, obs.rank) == (36, 29)
    before, after = obs.delta_std_prior, obs.delta_std_after
    xy_rz = [0, 1, 5]
    for i in xy_rz:  # x, y, rz: every cross-talk observable, a global scale left
        off = [j for j in range(6) if j != i]
        assert np.all(after[i, off] < 1e-2 * before[i, off])
        assert after[i, i] == pytest.approx(TOL / np.sqrt(8), rel=1e-6)  # 8 x/y channels
    # z, rx, ry (the four z channels, one redundant): x, y -> z, rx, ry stay as stated
    for i in (2, 3, 4):
        assert np.all(after[i, :2] > 0.7 * before[i, :2])


def test_a_non_coplanar_layout_determines_one_more_combination() -> None:
    pos, d = paper_set()
    pos = pos.copy()
    pos[:3, 2] = 0.05  # the first accelerometer 50 mm higher
    prior = sc.prior_std(np.full(12, TOL), np.full(12, TOL))
    assert sc.observability(pos, d, np.ones(12), prior).rank == 30


def test_the_estimate_removes_the_observable_cross_talk() -> None:
    pos, d = paper_set()
    prior = sc.prior_std(np.full(12, TOL), np.full(12, TOL))
    params = np.random.default_rng(3).standard_normal(36) * prior
    cal, _ = calibrate(pos, d, params, seed=4)
    assert cal.determined == 29
    assert cal.residual_rms_after == pytest.approx(NOISE_M_S2, rel=0.05)
    assert cal.residual_rms_before > 2 * NOISE_M_S2
    before, after = delta(pos, d, params, None), delta(pos, d, params, cal)
    for i in (0, 1, 5):
        off = [j for j in range(6) if j != i]
        assert np.abs(after[i, off]).max() < 0.05 * np.abs(before[i, off]).max()
    # within its stated posterior std where observable (the floor: 2 % of the prior)
    obs = sc.observability(pos, d, np.ones(12), prior)
    err = (cal.params - params) / prior
    observable = err - obs.unobservable @ (obs.unobservable.T @ err)
    assert np.abs(observable).max() < 3 * sc.MODEL_FLOOR


def test_the_budget_after_the_correction_is_honest() -> None:
    """Over seeded sets and random motions, the corrected 6-DOF error against the stated
    u of the calibrated budget: beyond 2 u as often as a Gaussian would be (5 %)."""
    pos, d = paper_set()
    rng = np.random.default_rng(9)
    z: list[np.ndarray] = []
    for seed in range(12):
        prior = sc.prior_std(np.full(12, TOL), np.full(12, TOL))
        params = rng.standard_normal(36) * prior
        cal, _ = calibrate(pos, d, params, seed=100 + seed)
        budget = cal.budget(pos, d, np.ones(12))
        dl = delta(pos, d, params, cal)
        for _ in range(20):  # one large axis and a small one in phase, as the tests have
            c = np.zeros(6)
            c[rng.integers(6)] = 10 ** rng.uniform(-1, 0.5)
            c[rng.integers(6)] += 10 ** rng.uniform(-4, -2)
            measured = np.abs((np.eye(6) + dl) @ c)
            u = budget.uncertainty(c[None, :].astype(complex))[0]
            z.append(np.abs(measured - np.abs(c)) / u)
    zz = np.concatenate(z)
    assert 0.005 <= np.mean(zz > 2) <= 0.10  # 1.2 %: the floor (2 % of the prior) is cautious
    assert np.mean(zz > 3) < 0.02


def test_without_tolerances_nothing_is_corrected() -> None:
    pos, d = paper_set()
    moments = sc.ChannelMoments.empty(12)
    moments.add(readings(pos, d, np.zeros(36), seed=1, n_ticks=5000))
    cal = sc.estimate(moments, pos, d, np.ones(12), np.zeros(36))
    assert np.all(cal.params == 0) and np.all(cal.covariance == 0)
    np.testing.assert_allclose(cal.directions(d), d)
    assert np.all(cal.budget(pos, d, np.ones(12)).matrices == 0)


def test_moments_in_blocks_equal_one_batch() -> None:
    pos, d = paper_set()
    y = readings(pos, d, np.zeros(36), seed=2, n_ticks=1000)
    one, parts = sc.ChannelMoments.empty(12), sc.ChannelMoments.empty(12)
    one.add(y)
    for start in range(0, 1000, 250):
        parts.add(y[start:start + 250])
    np.testing.assert_allclose(parts.scatter(), one.scatter(), rtol=1e-10, atol=1e-12)
    assert parts.n_ticks == one.n_ticks == 1000
