"""Synthesis and demodulation kernels: exact phase over long runs, accurate estimates."""

import numpy as np

from microvib.controller.core import kernels as K

FS = 5000
FS_UHZ = FS * K.UHZ


def test_synthesis_is_exact_far_into_a_run():
    freqs = np.array([5.0, 150.0, 299.5])
    c = np.array([[1 + 2j] * 6, [0.5j] * 6, [-3.0] * 6])
    out = np.zeros((250, 6))
    z, rot = np.zeros(3, complex), np.zeros(3, complex)
    k0 = 123_456_789_000  # ~ 285 days at 5 kHz
    K.synth_block(k0, K.to_uhz(freqs), c, c, 0, 0, FS_UHZ, out, z, rot)
    k = np.arange(k0, k0 + 250)
    ref = sum((c[i][None, :] * np.exp(2j * np.pi * ((f * 2 * k) % (2 * FS)) / (2 * FS))
               [:, None]).real for i, f in enumerate(freqs))
    np.testing.assert_allclose(out, ref, atol=1e-11)


def test_cosine_blend_between_coefficients():
    freqs = np.array([0.0])  # DC line: the output is the blended coefficient itself
    c0, c1 = np.zeros((1, 6), complex), np.ones((1, 6), complex) * 2.0
    out = np.zeros((100, 6))
    z, rot = np.zeros(1, complex), np.zeros(1, complex)
    K.synth_block(0, K.to_uhz(freqs), c0, c1, 10, 50, FS_UHZ, out, z, rot)
    s = 0.5 - 0.5 * np.cos(np.pi * np.clip((np.arange(100) - 10) / 50, 0, 1))
    np.testing.assert_allclose(out[:, 0], 2.0 * s, atol=1e-12)


def test_demodulation_recovers_amplitude_and_phase():
    freqs = np.array([20.0, 150.0, 300.0])
    amp = np.array([[0.3 * np.exp(0.4j), 1.0, 2.0j, 0.0, 0.1, 5.0],
                    [1.0, 0.0, 0.7 * np.exp(-2j), 3.0, 0.0, 0.2],
                    [0.5, 0.5, 0.5, 0.5, 0.5, 0.5j]])
    k0 = 10_000_000_017
    n = K.window_ticks(freqs, FS, 0.1, 2.0)
    assert n == 500  # 0.1 s: an integer number of periods of 20, 150 and 300 Hz
    k = np.arange(k0, k0 + n)
    sig = sum((amp[i][None, :] * np.exp(2j * np.pi * ((f * k) % FS) / FS)[:, None]).real
              for i, f in enumerate(freqs))
    acc = np.zeros((3, 6), complex)
    z, rot = np.zeros(3, complex), np.zeros(3, complex)
    got = 0
    for b in range(0, n, 125):  # block by block, as feedback arrives
        got += K.demod_block(k0 + b, sig[b:b + 125], K.to_uhz(freqs), k0, k0 + n, FS_UHZ, acc,
                             z, rot)
    assert got == n
    np.testing.assert_allclose(2 * acc / n, amp, atol=1e-10)


def _demod(kernel, sig, freqs, k0, block=250):
    acc = np.zeros((len(freqs), sig.shape[1]), complex)
    z, rot = np.zeros(len(freqs), complex), np.zeros(len(freqs), complex)
    norm = 0.0
    for b in range(0, len(sig), block):
        norm += kernel(k0 + b, sig[b:b + block], K.to_uhz(freqs), k0, k0 + len(sig), FS_UHZ,
                       acc, z, rot)
    return 2 * acc / norm


def test_hann_demodulation_is_exact_and_rejects_a_ringing_mode():
    """A 5 Hz line over 20 periods plus a decaying 4.15 Hz ring (a suspension mode
    excited by a transient) of the same size: the Hann window recovers the line within
    1 % (0.5 %), the rectangular one misses by 5 %."""
    freqs = np.array([5.0])
    k0 = 7_000_000_123
    k = np.arange(k0, k0 + 20_000)
    t = (k - k0) / FS
    c = 0.3 * np.exp(0.7j)  # the line's phasor (cosine reference at absolute tick k)
    line = c * np.exp(2j * np.pi * ((5 * k) % FS) / FS)
    ring = 0.3 * np.exp(-t / 2.8) * np.cos(2 * np.pi * 4.15 * t + 1.0)
    sig = np.stack([line.real, line.real + ring], axis=1)
    for kernel in (K.demod_block, K.demod_block_hann):
        np.testing.assert_allclose(_demod(kernel, sig, freqs, k0)[0, 0], c, atol=1e-12)
    err = {kern.__name__: abs(_demod(kern, sig, freqs, k0)[0, 1] / c - 1)
           for kern in (K.demod_block, K.demod_block_hann)}
    assert err["demod_block_hann"] < 0.01 < 0.04 < err["demod_block"], err  # 0.5 %, 5.3 %


def test_window_ticks_and_peaks():
    assert K.window_ticks(np.array([6.0]), FS, 0.1, 2.0) == 2500  # 3 periods of 6 Hz
    assert K.window_ticks(np.array([5.0]), FS, 1.0, 2.0) == 5000
    assert K.window_ticks(np.array([7.3]), FS, 0.1, 2.0) == 500  # no short exact window
    out = np.zeros(6)
    a = np.zeros((4, 6))
    a[2, 3] = -7.0
    assert K.block_peaks(a, out) and out[3] == 7.0
    a[1, 1] = np.nan
    assert not K.block_peaks(a, out)
