"""An independent check of a sweep's recorded profile, from the raw channels alone.

Not the pipeline's code: the channels' volts are calibrated with the recorded channel
table and reduced to 6-DOF at O by plain least squares over the rigid-body kinematics
(a_ch = d . (a + alpha x r)); in each recorded profile point's window, the drive
frequency is found from the data (zero-padded Hann spectrum peak of the axis, refined by
a golden-section search of the least-squares fit energy of a chirp whose sweep rate the
spec's law gives), and the amplitude is the least-squares fit of that chirp (cos, sin,
DC). The checker compares it with the reference of the spec and with what the pipeline
recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from microvib.proto.sweepspec import SweepSpec

AXES = ("x", "y", "z", "rx", "ry", "rz")


def reduce_raw(f: h5py.File) -> tuple[np.ndarray, np.ndarray]:
    """(ticks (n,), accel6 (n, 6) SI) from /sensors/volts and /channels."""
    ch = f["channels"]
    pos, d = np.asarray(ch["position_m"]), np.asarray(ch["direction"])
    sens = np.asarray(ch["sensitivity_v_per_m_s2"])
    volts, k = np.asarray(f["sensors/volts"]), np.asarray(f["sensors/k"])
    keep = k >= 0
    accel_ch = volts[keep] / sens[None, :]
    g = np.hstack([d, np.cross(pos, d)])  # (C, 6): d . a + (r x d) . alpha
    sol, *_ = np.linalg.lstsq(g, accel_ch.T, rcond=None)
    return k[keep], sol.T


def _fit(x: np.ndarray, t: np.ndarray, f_hz: float, beta: float) -> tuple[complex, float]:
    phi = 2 * np.pi * (f_hz * t + 0.5 * beta * t**2)
    basis = np.column_stack([np.cos(phi), np.sin(phi), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    fitted = basis @ coef
    return complex(coef[0] - 1j * coef[1]), float(fitted @ fitted)


def chirp_estimate(x: np.ndarray, fs: float, beta_hz_s: float, f_guess: float
                   ) -> tuple[float, complex]:
    """(frequency at the window's centre, Hz; phasor) of the dominant chirp in x (n,)."""
    n = len(x)
    t = (np.arange(n) - (n - 1) / 2) / fs
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(n), 16 * n))
    freqs = np.fft.rfftfreq(16 * n, 1 / fs)
    band = (freqs > 0.7 * f_guess) & (freqs < 1.3 * f_guess)
    f0 = float(freqs[band][np.argmax(spec[band])])
    lo, hi = f0 - 2 * fs / (16 * n), f0 + 2 * fs / (16 * n)
    g = (math.sqrt(5) - 1) / 2
    for _ in range(60):  # golden section on the fit energy
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        if _fit(x, t, a, beta_hz_s)[1] > _fit(x, t, b, beta_hz_s)[1]:
            hi = b
        else:
            lo = a
    f_c = 0.5 * (lo + hi)
    return f_c, _fit(x, t, f_c, beta_hz_s)[0]


@dataclass
class Check:
    """Per profile point of one axis: frequency (independent), Hz; amplitude
    (independent) and recorded, SI; the spec's reference there, SI."""

    freq_hz: np.ndarray
    independent: np.ndarray
    recorded: np.ndarray
    reference: np.ndarray
    notched_target: np.ndarray
    window_k0: np.ndarray  # each point's window: first tick, ticks
    window_n: np.ndarray
    pass_index: np.ndarray

    def dev_db(self) -> np.ndarray:
        """The independent estimate's deviation from the spec's reference, dB."""
        out: np.ndarray = 20 * np.log10(self.independent / self.reference)
        return out

    def agreement_db(self) -> np.ndarray:
        """Independent vs recorded, dB."""
        out: np.ndarray = 20 * np.log10(self.independent / self.recorded)
        return out


def check_recording(path: str | Path, spec: SweepSpec, axis: str, stride: int = 1) -> Check:
    """The independent estimate at every stride-th recorded profile point of `axis`."""
    a = AXES.index(axis)
    with h5py.File(path, "r") as f:
        fs = float(f.attrs["tick_rate_hz"])
        ticks, acc = reduce_raw(f)
        res = np.asarray(f["results"])
    # each pass's complete profile: its last message (the live increments come before it)
    k_last = {int(i): res["k"][res["iteration"] == i].max() for i in np.unique(res["iteration"])}
    last = res["k"] == np.array([k_last[int(i)] for i in res["iteration"]])
    rows = res[last & (res["axis"] == axis.encode())][::stride]
    fi, ind = [], []
    for r in rows:
        k0, n = int(r["window_k0"]), round(float(r["window_s"]) * fs)
        i0 = int(np.searchsorted(ticks, k0))
        x = acc[i0:i0 + n, a]
        f_guess = float(r["freq_hz"])
        octave_rate = spec.rate_oct_min / 60 if spec.rate_oct_min else None
        if octave_rate is not None:
            beta = f_guess * math.log(2) * octave_rate
        else:
            beta = (spec.end_hz - spec.start_hz) / spec.pass_s()
        f_c, ph = chirp_estimate(x, fs, beta, f_guess)
        fi.append(f_c)
        ind.append(abs(ph))
    freq = np.array(fi)
    ref = np.abs(spec.reference_si(freq)[:, a])
    return Check(freq, np.array(ind), rows["actual"].astype(float), ref,
                 rows["target"].astype(float), rows["window_k0"].astype(int),
                 np.round(rows["window_s"].astype(float) * fs).astype(int),
                 rows["iteration"].astype(int))
