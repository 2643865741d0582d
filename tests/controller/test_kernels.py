"""Synthesis and demodulation kernels: exact phase over long runs, accurate estimates."""

import numpy as np

from microvib.controller.core import kernels as K
from microvib.controller.core.engine import Measurement
from microvib.proto import estimation as est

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


def _fit(sig, freqs, k0, taper="rect", block=125):
    """The PLC's streaming accumulation, block by block as feedback arrives, then the fit."""
    proj = np.zeros((len(freqs), sig.shape[1]), complex)
    moments = np.zeros((3, sig.shape[1]))
    z, rot = np.zeros(len(freqs), complex), np.zeros(len(freqs), complex)
    got = 0
    for b in range(0, len(sig), block):
        got += K.lsq_block(k0 + b, sig[b:b + block], K.to_uhz(freqs), k0, k0 + len(sig),
                           FS_UHZ, taper == "hann", proj, moments, z, rot)
    assert got == len(sig)
    anchor = est.anchors(freqs, k0, FS)
    basis = est.fit_basis(freqs, len(sig), FS, taper)
    return est.solve(basis, proj * anchor[:, None], moments, anchor, k0)


def _lines(amp, freqs, k):
    return sum((amp[i][None, :] * np.exp(2j * np.pi * ((f * k) % FS) / FS)[:, None]).real
               for i, f in enumerate(freqs))


def test_streaming_fit_recovers_amplitude_and_phase():
    freqs = np.array([20.0, 150.0, 300.0])
    amp = np.array([[0.3 * np.exp(0.4j), 1.0, 2.0j, 0.0, 0.1, 5.0],
                    [1.0, 0.0, 0.7 * np.exp(-2j), 3.0, 0.0, 0.2],
                    [0.5, 0.5, 0.5, 0.5, 0.5, 0.5j]])
    k0 = 10_000_000_017
    n = K.window_ticks(freqs, FS, 0.1, 2.0)
    assert n == 500  # 0.1 s: an integer number of periods of 20, 150 and 300 Hz
    fit = _fit(_lines(amp, freqs, np.arange(k0, k0 + n)) + 0.2, freqs, k0)
    np.testing.assert_allclose(fit.phasors, amp, atol=1e-10)
    np.testing.assert_allclose(fit.dc, 0.2, atol=1e-10)


def test_streaming_fit_equals_the_batch_fit_on_incommensurate_lines():
    """7.4535 and 33 Hz share no short whole-period window: the joint fit has no leakage
    (a 1 mg line beside a 50 mg one), streaming and batch agree, with noise and drift."""
    freqs = np.array([7.4535, 33.0])
    amp = np.zeros((2, 6), complex)
    amp[0, 0], amp[1, 1] = 1e-3 * 9.80665, 50e-3 * 9.80665 * np.exp(1j)
    k0 = 3_000_000_001
    k = np.arange(k0, k0 + 7000)
    sig = _lines(amp, freqs, k) + 1e-4 * (k - k0)[:, None] / 7000
    fit = _fit(sig, freqs, k0)
    np.testing.assert_allclose(fit.phasors, amp, atol=1e-11)
    noisy = sig + 1e-5 * np.random.default_rng(3).standard_normal(sig.shape)
    for taper in ("rect", "hann"):
        a, b = _fit(noisy, freqs, k0, taper), est.fit_lines(noisy, k0, freqs, FS, taper)
        np.testing.assert_allclose(a.phasors, b.phasors, atol=1e-13)
        # the residual is sum x^2 - theta . b: at 50 mg over 10 ug of noise the
        # subtraction keeps about six digits, plenty for an uncertainty
        np.testing.assert_allclose(a.u_noise, b.u_noise, rtol=1e-4)


def test_hann_fit_is_exact_and_rejects_a_ringing_mode():
    """A 5 Hz line over 20 periods plus a decaying 4.15 Hz ring (a suspension mode
    excited by a transient) of the same size: the Hann-weighted fit recovers the line
    within 1 %, the rectangular one misses by more."""
    freqs = np.array([5.0])
    k0 = 7_000_000_123
    k = np.arange(k0, k0 + 20_000)
    t = (k - k0) / FS
    c = 0.3 * np.exp(0.7j)  # the line's phasor (cosine reference at absolute tick k)
    line = c * np.exp(2j * np.pi * ((5 * k) % FS) / FS)
    ring = 0.3 * np.exp(-t / 2.8) * np.cos(2 * np.pi * 4.15 * t + 1.0)
    sig = np.stack([line.real, line.real + ring], axis=1)
    err = {}
    for taper in ("rect", "hann"):
        fit = _fit(sig, freqs, k0, taper, block=250)
        np.testing.assert_allclose(fit.phasors[0, 0], c, atol=1e-12)
        err[taper] = abs(fit.phasors[0, 1] / c - 1)
    assert err["hann"] < 0.01 < err["rect"], err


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


def test_harmonics_fitted_beside_the_lines_keep_them_out():
    """The rig's 2nd harmonic of a 5.612 Hz line (11.224 Hz) beside an 11.152 Hz line:
    fitted as a nuisance it no longer passes for the line (over 4 s; the harmonics that
    are lines themselves are not added twice)."""
    freqs = np.array([5.612, 11.152])
    nuisance = est.harmonics(freqs, 3, 2500.0)
    np.testing.assert_allclose(nuisance, [11.224, 16.836, 22.304, 33.456])
    assert list(est.harmonics(np.array([10.0, 20.0]), 3, 2500.0)) == [30.0, 40.0, 60.0]
    k0 = 1_000_003
    k = np.arange(k0, k0 + 20_000)
    amp = np.zeros((3, 6), complex)
    amp[0, 0], amp[1, 3], amp[2, 2] = 0.08, 0.03, 2.5e-4  # line, line, harmonic on z
    sig = _lines(amp, np.array([5.612, 11.152, 11.224]), k)
    plain = est.fit_lines(sig, k0, freqs, FS, "hann")
    both = est.fit_lines(sig, k0, np.concatenate([freqs, nuisance]), FS, "hann")
    assert abs(plain.phasors[1, 2]) > 1e-4  # the harmonic read as an off-axis residual
    assert abs(both.phasors[1, 2]) < 1e-9


def test_a_long_windows_gram_is_summed_in_parts_to_the_same_matrix() -> None:
    """A 3000 s dwell's result window is 15 M ticks: its Gram matrix is summed in parts
    (bounded memory), and agrees with the one-piece product to rounding."""
    from microvib.proto import estimation as est

    freqs = np.array([7.4535, 33.0, 120.1234])
    n = est.GRAM_CHUNK_TICKS * 3 + 1234
    w = est.taper_weights(n, "hann")
    g, g2 = est._grams(freqs, n, 5000, w)
    a = est.design(freqs, n, 5000)
    aw = a * w[:, None]
    np.testing.assert_allclose(g, a.T @ aw, rtol=0, atol=1e-12 * np.abs(g).max())
    np.testing.assert_allclose(g2, aw.T @ aw, rtol=0, atol=1e-12 * np.abs(g2).max())


def test_near_intermodulation_products_are_fitted_and_kept_out_of_the_lines():
    """vlight039 of `microvib verify`: a large ry line at 5.7329 Hz and a z line at
    16.768 Hz move the platform at their difference, 11.0351 Hz, 0.604 Hz from an rx line
    at 11.639 Hz. Fitted beside the lines (as harmonics are), that product no longer reads
    as the 11.639 Hz line's off-axis residual in a 1.7 s Hann window (it read 6.8 %)."""
    freqs = np.array([5.7329, 11.639, 16.768])
    nuisance = est.harmonics(freqs, 3, 2500.0)
    assert 11.0351 in nuisance  # 0.604 Hz from 11.639 Hz
    assert 22.5009 not in nuisance and 28.4009 not in nuisance  # sums 5.86 / 11.6 Hz away
    k0 = 7_000_001
    k = np.arange(k0, k0 + 8_500)
    amp = np.zeros((3, 6), complex)
    amp[0, 4], amp[1, 3], amp[2, 4] = 2.41, 0.01366, 5.8e-4  # ry line, rx line, ry product
    sig = _lines(amp, np.array([5.7329, 11.639, 11.0351]), k)
    harm_only = np.array([f for f in nuisance if f != 11.0351])
    plain = est.fit_lines(sig, k0, np.concatenate([freqs, harm_only]), FS, "hann")
    both = est.fit_lines(sig, k0, np.concatenate([freqs, nuisance]), FS, "hann")
    assert abs(plain.phasors[1, 4]) > 0.02 * amp[1, 3].real  # leaked: > 2 % off-axis
    assert abs(both.phasors[1, 4]) < 1e-9
    np.testing.assert_allclose(both.phasors[1, 3], amp[1, 3], atol=1e-9)


def test_intermodulation_products_taken_only_between_half_and_two_hz_from_a_line():
    """Nearer than 0.5 Hz a product cannot be told from the line in the PLC's windows
    (fitted, it made the fit degenerate); 2 Hz or more away it reaches a line only
    through sidelobes; at most as many products as lines, the nearest to a line first;
    none that is a line or a harmonic."""
    h = set(est.harmonics(np.array([10.0, 30.0, 40.3]), 3, 2500.0))
    assert not h & {40.0, 10.3, 70.3, 50.3}  # 0.3 Hz or >= 10 Hz from a line
    assert list(est.harmonics(np.array([10.0, 21.0]), 3, 2500.0)) == [11.0, 20, 30, 42, 63]
    # 16.0, 5.9, 11.9 (0.9 Hz), 6.0 (1 Hz) taken; 21.9, 3.1 (1.9 Hz) are 5th and 6th;
    # 15 = 3 x 5 and 22 = 2 x 11 are harmonics (taken once)
    got = est.harmonics(np.array([5.0, 11.0, 16.9, 20.0]), 3, 2500.0)
    np.testing.assert_allclose(got, [5.9, 6.0, 10.0, 11.9, 15.0, 16.0, 22.0, 33.0, 33.8,
                                     40.0, 50.7, 60.0])
    assert list(est.harmonics(np.array([10.0, 21.0]), 1, 2500.0)) == []  # order 1: none


def _monitor_window(x: np.ndarray, fs: int = 5000) -> Measurement:
    n = x.shape[0]
    m = Measurement(0, n, np.array([10.0]), "monitor", "hann", np.array([10.6, 20.0]),
                    np.array([20.0]))
    m.proj, m.moments, _ = est.statistics(x, 0, np.array([10.0, 10.6, 20.0]), fs, "hann")
    m.n = n
    m.finish(fs)
    return m


def test_a_monitor_windows_model_uncertainty_covers_what_a_degenerate_fit_reads():
    """A 0.51 s window fits a line at 10 Hz beside a product nuisance 0.6 Hz from it: the
    two cannot be told apart in it. Motion the model lacks (10.3 Hz, 13 Hz) on an axis
    whose line is zero reads as 0.5-1.4 at the line with u_noise 0.001-0.05: a false
    abort. The check fit (the harmonic alone) disagrees by as much, and that is u_model.
    Without such motion the model part stays at the noise's scale."""
    fs, n = 5000, 2550
    t = np.arange(n) / fs
    rng = np.random.default_rng(3)
    for tone_hz in (10.3, 13.0, None):
        x = 1e-3 * rng.standard_normal((n, 6))
        x[:, 1] += np.cos(2 * np.pi * 10.0 * t)  # the line, on y
        if tone_hz is not None:
            x[:, 0] += np.cos(2 * np.pi * tone_hz * t + 0.3)  # unmodelled, on x
        m = _monitor_window(x, fs)
        read, u = abs(m.phasors[0, 0]), np.hypot(m.u_noise[0, 0], m.u_model[0, 0])
        if tone_hz is not None:
            assert read > 0.3 and read > 10 * m.u_noise[0, 0]  # the degenerate reading
        assert read < 2.0 * u  # within two of the uncertainties the monitor judges with
        assert abs(abs(m.phasors[0, 1]) - 1.0) < 1e-3 and m.u_model[0, 1] < 1e-3
        if tone_hz is None:
            assert m.u_model[0, 0] < 3 * m.u_noise[0, 0]


def test_the_check_fit_runs_when_the_monitor_first_reads_u_model(monkeypatch):
    """The window's completion pays for its fit only; the check fit (~1 ms at 32 lines)
    comes with the first read of u_model, in the block that judges the window, once."""
    fs, n = 5000, 2550
    t = np.arange(n) / fs
    x = 1e-3 * np.random.default_rng(4).standard_normal((n, 6))
    x[:, 0] += np.cos(2 * np.pi * 10.3 * t)
    eager = _monitor_window(x, fs).u_model.copy()
    solved = []
    solve = est.solve
    monkeypatch.setattr(est, "solve", lambda *a: solved.append(1) or solve(*a))
    m = _monitor_window(x, fs)
    assert len(solved) == 1  # the window's own fit
    assert np.array_equal(m.u_model, eager) and len(solved) == 2
    assert np.array_equal(m.u_model, eager) and len(solved) == 2
