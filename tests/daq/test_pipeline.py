"""Channel health and the block pipeline: dead, clipped and NaN channels; exclusion; validity."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.health import HealthSettings
from microvib.daq.core.pipeline import Accel6Pipeline
from microvib.daq.core.reduction import SpanError
from microvib.proto.estimation import fit_lines
from tests.daq.helpers import FS, MG, rigid_motion, sensor_volts, triax_channels

B = 250
LINES = [(10.0, np.array([80, 40, 60, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.5, 0.3, 0.7]),
          [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]),
         (150.0, np.array([3, 2, 1, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.35, 0.4, 0.45]),
          [0.3] * 6)]


def _run(pipe: Accel6Pipeline, n_blocks: int, kill=None, noise: float = 0.0, seed: int = 1):
    """Feed n_blocks; kill(k0, volts) may corrupt channels in place. Returns the accel6
    stream, the true stream, the reports and the k0 of each block."""
    table = pipe.table
    rng = np.random.default_rng(seed)
    est, true, reports = [], [], []
    for b in range(n_blocks):
        k0 = b * B
        acc, w = rigid_motion(k0, B, LINES)
        volts = sensor_volts(table, acc, w)
        if noise:
            volts += rng.normal(scale=noise, size=volts.shape)
        if kill is not None:
            kill(k0, volts)
        out, rep = pipe.process(k0, volts)
        est.append(out.copy())
        true.append(acc)
        reports.append(rep)
    return np.vstack(est), np.vstack(true), reports


def _table(**kw) -> ChannelTable:
    return ChannelTable.from_channels(triax_channels(**kw))


def _changes(reports):
    return [c for r in reports for c in r.changes]


def test_healthy_run_has_no_changes_and_is_exact() -> None:
    pipe = Accel6Pipeline(_table())
    est, true, reps = _run(pipe, 20)
    assert not _changes(reps) and all(r.valid and r.excluded == () for r in reps)
    assert np.abs(est - true).max() < 1e-4 * np.abs(true).max()


def test_platform_at_rest_without_noise_is_not_declared_dead() -> None:
    pipe = Accel6Pipeline(_table())
    for b in range(40):
        _, rep = pipe.process(b * B, np.zeros((B, 12)))
        assert rep.valid and not rep.changes


@pytest.mark.parametrize("stuck_v", [0.0, 0.37])
def test_dead_channel_detected_within_0p1_s_and_excluded(stuck_v: float) -> None:
    k_death = 2 * FS + 77  # mid-block, 2 s into the run

    def kill(k0, volts):
        ticks = k0 + np.arange(volts.shape[0])
        volts[ticks >= k_death, 7] = stuck_v

    pipe = Accel6Pipeline(_table(bits=16))
    est, _, reps = _run(pipe, 60, kill, noise=2e-4)
    (ch,) = _changes(reps)
    assert (ch.channel, ch.kind, ch.cause) == (7, "fault", "flat")
    assert 0 < ch.k - k_death <= 0.1 * FS
    assert reps[-1].excluded == (7,) and reps[-1].valid
    k_after = ch.k + B  # from the block after detection on (est row = tick)
    after = slice(k_after, None)
    n = (est.shape[0] - k_after) // 500 * 500  # whole periods of 10 and 150 Hz
    fit = fit_lines(est[k_after:k_after + n], k_after, np.array([f for f, _, _ in LINES]), FS)
    for (f, amp, _), got in zip(LINES, np.abs(fit.phasors), strict=True):
        assert np.all(np.abs(got - amp) <= 0.01 * amp), (f, got / amp - 1)
    # without noise the degraded set is exact sample by sample but for the neglected
    # centripetal term, which an asymmetric set no longer rejects (~1e-4 here)
    est0, true0, _ = _run(Accel6Pipeline(_table(bits=16)), 60, kill)
    assert np.abs(est0[after] - true0[after]).max() < 1e-3 * np.abs(true0).max()


def test_nan_channel_excluded_in_its_own_block() -> None:
    def kill(k0, volts):
        if k0 >= 5 * B:
            volts[10:, 3] = np.nan

    pipe = Accel6Pipeline(_table())
    est, true, reps = _run(pipe, 10, kill)
    assert np.all(np.isfinite(est))
    (ch,) = _changes(reps)
    assert (ch.channel, ch.cause, ch.k) == (3, "non-finite", 5 * B + 10)
    assert reps[5].switched and reps[5].excluded == (3,)
    assert np.abs(est - true).max() < 1e-4 * np.abs(true).max()


def test_clipped_channel_excluded() -> None:
    def kill(k0, volts):
        if k0 >= 3 * B:
            volts[:, 0] = 10.0  # at the ADC rail

    pipe = Accel6Pipeline(_table())
    _, _, reps = _run(pipe, 6, kill)
    (ch,) = _changes(reps)
    assert (ch.channel, ch.cause, ch.k) == (0, "clipped", 3 * B)


def test_enough_dead_channels_make_accel6_invalid() -> None:
    def kill(k0, volts):
        if k0 >= 4 * B:
            volts[:, :6] = 0.0  # two of four triaxes dead: rotation about their line lost

    pipe = Accel6Pipeline(_table())
    est, _, reps = _run(pipe, 12, kill)
    assert {c.channel for c in _changes(reps)} == set(range(6))
    assert reps[-1].valid is False and reps[-1].excluded == tuple(range(6))
    assert np.all(est[-B:] == 0.0)


def test_recovery_after_the_channel_shows_life() -> None:
    def kill(k0, volts):
        if 4 * B <= k0 < 8 * B:
            volts[:, 5] = np.nan

    pipe = Accel6Pipeline(_table(), HealthSettings(recover_ticks=500))
    _, _, reps = _run(pipe, 14, kill)
    kinds = [(c.channel, c.kind) for c in _changes(reps)]
    assert kinds == [(5, "fault"), (5, "restored")]
    assert reps[-1].excluded == () and reps[-1].valid


def test_full_set_that_cannot_span_is_refused_at_start() -> None:
    with pytest.raises(SpanError):
        Accel6Pipeline(ChannelTable.from_channels(triax_channels(angles_deg=(0, 180))))


def test_same_bytes_in_same_bytes_out() -> None:
    def kill(k0, volts):
        volts[k0 + np.arange(B) > 1500, 2] = 0.0

    a, _, _ = _run(Accel6Pipeline(_table()), 16, kill, noise=1e-4, seed=9)
    b, _, _ = _run(Accel6Pipeline(_table()), 16, kill, noise=1e-4, seed=9)
    assert a.tobytes() == b.tobytes()


def test_channels_orthogonal_to_the_motion_are_not_dead() -> None:
    """x-only motion without noise: the z channels read exactly 0 V and are right to."""
    pipe = Accel6Pipeline(_table())
    x_only = [(5.0, np.array([90, 0, 0, 0, 0, 0]) * MG, [0.0] * 6)]
    for b in range(40):
        acc, _ = rigid_motion(b * B, B, x_only)
        volts = sensor_volts(pipe.table, acc)
        assert np.all(volts[:, 2::3] == 0.0)
        _, rep = pipe.process(b * B, volts)
        assert rep.valid and not rep.changes


def test_channel_dead_from_the_start_on_a_moving_axis_is_caught() -> None:
    pipe = Accel6Pipeline(_table())
    x_only = [(5.0, np.array([90, 0, 0, 0, 0, 0]) * MG, [0.0] * 6)]
    changes = []
    for b in range(10):
        acc, _ = rigid_motion(b * B, B, x_only)
        volts = sensor_volts(pipe.table, acc)
        volts[:, 3] = 0.0  # s2x never worked
        changes += pipe.process(b * B, volts)[1].changes
    assert [(c.channel, c.cause) for c in changes] == [(3, "flat")]
    assert changes[0].k <= 0.1 * FS
