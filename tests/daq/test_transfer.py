"""daq.core.transfer: the transfer from a narrowband reference to other channels."""

from __future__ import annotations

import numpy as np

from microvib.daq.core.transfer import analytic, window_transfer


def test_transfer_of_a_chirp_to_delayed_scaled_channels() -> None:
    fs, n = 5000, 50_000
    t = np.arange(n) / fs
    phi = 2 * np.pi * (20 * t + 0.5 * 2.0 * t**2)  # 20 -> 40 Hz in 10 s
    ref = 3.0 * np.cos(phi)
    t_true = np.array([0.5 * np.exp(0.3j), 2.0 * np.exp(-1.2j)])
    chans = np.column_stack([(c * 3.0 * np.exp(1j * phi)).real for c in t_true])
    chans += 1e-3 * np.random.default_rng(2).standard_normal(chans.shape)
    z = analytic(ref)
    got = window_transfer(z[20_000:21_000], chans[20_000:21_000])
    np.testing.assert_allclose(got, t_true, rtol=2e-3)
