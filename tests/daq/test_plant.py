"""The DAQ against the plant engineer's simulated rig (microvib.plant_sim.core): accel6
versus the plant's true acceleration at O, the noise spread of line estimates, and a
channel killed mid-run. The test process may import both services; the services never
import each other."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.lines import line_sigma
from microvib.daq.core.pipeline import Accel6Pipeline
from microvib.plant_sim.core.info import plant_info
from microvib.plant_sim.core.inverse_dynamics import rig_line_forces_n
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.rig_file import load_rig
from tests.daq.helpers import FS, MG, demodulate

B = 250
# The paper's largest levels, one line each: z 100.71 mg at 100 Hz (Table 3), rz 7316
# mrad/s^2 at 20 Hz (Table 4), and rx 1000 mrad/s^2 at 6 Hz (the largest rotation angle).
LARGEST = [(100.0, 2, 100.71 * MG), (20.0, 5, 7.31644), (6.0, 3, 1.0)]


def _drive(rig, freq_hz: float, axis: int, amp: float, n_blocks: int, ramp_s: float = 0.2,
           kill=None, kind: str = "nonlinear"):
    """Run the plant under the eq. (9) forces for one line; reduce its volts with the DAQ
    pipeline. Returns (accel6 (n, 6), true accel at O (n, 6), reports)."""
    target = np.zeros((1, 6), dtype=complex)
    target[0, axis] = amp
    force = rig_line_forces_n(rig, np.array([freq_hz]), target)[0]
    plant = Plant(rig, kind=kind)
    table = ChannelTable.from_channels(plant_info(rig, kind).channels)
    pipe = Accel6Pipeline(table)
    est, true, reps = [], [], []
    volts = np.zeros((B, table.n_channels))
    applied = np.zeros((B, 6))
    ramp = round(ramp_s * FS)
    for b in range(n_blocks):
        k = b * B + np.arange(B)
        env = 0.5 * (1 - np.cos(np.pi * np.clip(k / ramp, 0, 1)))
        cmd = np.real(np.exp(2j * np.pi * freq_hz * k / FS)[:, None] * force[None, :])
        plant.step_block(b * B, cmd * env[:, None], volts, applied)
        if kill is not None:
            kill(b * B, volts)
        out, rep = pipe.process(b * B, volts)
        est.append(out.copy())
        true.append(plant.accel_true[:B].copy())
        reps.append(rep)
    return np.vstack(est), np.vstack(true), reps, pipe


def _rel(est: np.ndarray, true: np.ndarray, axis: int) -> float:
    """Max error over the run, relative to the peak of the driven axis."""
    return float(np.abs(est - true).max() / np.abs(true[:, axis]).max())


@pytest.mark.parametrize(("freq_hz", "axis", "amp"), LARGEST)
def test_accel6_equals_the_true_acceleration_at_o(freq_hz: float, axis: int,
                                                   amp: float) -> None:
    """Noise, quantisation, misalignment and spread off: 1e-6 relative at small amplitudes,
    0.1 % at the paper's largest levels (the neglected w x (w x r) and the platform-vs-base
    axes difference are both of the order of the rotation angle, < 7e-4 rad here)."""
    rig = load_rig(None).ideal()
    n_blocks = 12 if freq_hz >= 20 else 40
    small_est, small_true, _, _ = _drive(rig, freq_hz, axis, amp * 1e-4, n_blocks)
    assert _rel(small_est, small_true, axis) < 1e-6
    est, true, reps, _ = _drive(rig, freq_hz, axis, amp, n_blocks)
    assert all(r.valid and not r.changes for r in reps)
    assert _rel(est, true, axis) < 1e-3


def test_line_estimate_spread_matches_the_noise_density() -> None:
    """The plant at rest with its sensor noise on: the in-phase and quadrature estimates of
    a line scatter as the channel noise density predicts, within 20 %."""
    rig = load_rig(None)
    plant = Plant(rig, kind="linear")
    table = ChannelTable.from_channels(plant_info(rig, "linear").channels)
    pipe = Accel6Pipeline(table)
    window = 1000  # 0.2 s: 10 periods of 50 Hz
    n_win = 150
    volts = np.zeros((window, table.n_channels))
    applied = np.zeros((window, 6))
    iq = np.empty((n_win, 2, 6))
    for i in range(n_win):
        k0 = i * window
        plant.step_block(k0, np.zeros((window, 6)), volts, applied)
        out, rep = pipe.process(k0, volts)
        assert rep.valid and not rep.changes
        amp, ph = demodulate(out, k0, 50.0, FS)
        iq[i] = amp * np.cos(ph), -amp * np.sin(ph)
    predicted = line_sigma(pipe.reduction.matrix_m_s2, table.noise_density_m_s2_rthz,
                           window / FS)
    for part in (0, 1):
        ratio = iq[:, part].std(axis=0, ddof=1) / predicted
        assert np.all(np.abs(ratio - 1) < 0.2), ratio


def test_killed_channel_is_excluded_and_the_run_continues_within_1_percent() -> None:
    """Default rig (noise, misalignment, spread on), x 10 Hz 80 mg: a channel dies 1 s in;
    it is excluded within 0.1 s and the line amplitudes stay within 1 % of the truth."""
    rig = load_rig(None)
    k_death = FS + 123

    def kill(k0, volts):
        ticks = k0 + np.arange(volts.shape[0])
        volts[ticks >= k_death, 4] = 0.0  # A2y

    est, true, reps, pipe = _drive(rig, 10.0, 0, 80 * MG, 60, kill=kill)
    (ch,) = [c for r in reps for c in r.changes]
    assert ch.channel == 4 and ch.cause == "flat" and 0 < ch.k - k_death <= 0.1 * FS
    assert pipe.reduction.excluded == (4,) and pipe.valid
    k_after = (ch.k // B + 1) * B
    n = (est.shape[0] - k_after) // 500 * 500
    got, _ = demodulate(est[k_after:k_after + n], k_after, 10.0, FS)
    ref, _ = demodulate(true[k_after:k_after + n], k_after, 10.0, FS)
    assert abs(got[0] / ref[0] - 1) < 0.01
    # the other axes against the driven one; rotations as the acceleration they cause at
    # 0.1 m (the 5 mrad misalignment unknown to the DAQ alone is worth ~0.5 % here)
    err = np.abs(got - ref) * np.array([1, 1, 1, 0.1, 0.1, 0.1])
    assert np.all(err <= 0.01 * ref[0]), err / ref[0]


def test_enough_channels_killed_make_the_measurement_invalid() -> None:
    rig = load_rig(None)

    def kill(k0, volts):
        if k0 >= FS // 2:
            volts[:, 0:6] = 0.0  # A1 and A2 dead: rotation about their line is lost

    _, _, reps, pipe = _drive(rig, 10.0, 0, 80 * MG, 24, kill=kill)
    assert not pipe.valid and not reps[-1].valid
    first_invalid = next(i for i, r in enumerate(reps) if not r.valid)
    assert (first_invalid * B - FS // 2) <= 0.2 * FS  # six exclusions, one per block at most
