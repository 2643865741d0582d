"""Compiled per-tick kernels: line synthesis, the line fit's accumulator, block peaks.

Frequencies travel as integer micro-hertz (int64) so that the phase of line l at tick k,
2 pi ((f_uhz * k) mod fs_uhz) / fs_uhz, is exact however long the run; inside a block the
phasor is advanced by one complex rotation per tick (re-anchored exactly at every call,
so rounding never accumulates beyond one block). Phasor convention: a line with complex
amplitude C contributes Re(C exp(j 2 pi f k / fs)) = |C| cos(2 pi f t + arg C).
All kernels write into caller-owned arrays and allocate nothing per tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit

UHZ = 1_000_000  # micro-hertz per hertz


@njit(cache=True)
def mulmod(a: int, b: int, m: int) -> int:
    """(a * b) mod m for 0 <= a, b < m < 2**40 without int64 overflow."""
    hi = b >> 16
    lo = b & 0xFFFF
    r = (a * hi) % m
    r = (r * 65536) % m
    return (r + (a * lo) % m) % m


@njit(cache=True)
def anchor(f_uhz: np.ndarray, k0: int, fs_uhz: int, z: np.ndarray, rot: np.ndarray) -> None:
    """Exact phasor exp(j w k0 / fs) and per-tick rotation of each line into z, rot (L,)."""
    k0m = k0 % fs_uhz
    for i in range(f_uhz.shape[0]):
        cyc = mulmod(f_uhz[i] % fs_uhz, k0m, fs_uhz)
        ph = 2.0 * np.pi * cyc / fs_uhz
        z[i] = np.cos(ph) + 1j * np.sin(ph)
        dph = 2.0 * np.pi * (f_uhz[i] % fs_uhz) / fs_uhz
        rot[i] = np.cos(dph) + 1j * np.sin(dph)


@njit(cache=True)
def synth_block(k0: int, f_uhz: np.ndarray, c_from: np.ndarray, c_to: np.ndarray,
                kb: int, nb: int, fs_uhz: int, out: np.ndarray, z: np.ndarray,
                rot: np.ndarray) -> float:
    """Leg forces for ticks [k0, k0 + len(out)) into out (n, 6); returns max |force|.

    c_from, c_to (L, 6) complex: coefficients before and after a cosine blend that starts
    at tick kb and lasts nb ticks (nb = 0: a step at kb). z, rot (L,) complex scratch.
    """
    n_lines = f_uhz.shape[0]
    anchor(f_uhz, k0, fs_uhz, z, rot)
    peak = 0.0
    for t in range(out.shape[0]):
        k = k0 + t
        if k < kb:
            s = 0.0
        elif nb <= 0 or k >= kb + nb:
            s = 1.0
        else:
            s = 0.5 - 0.5 * np.cos(np.pi * (k - kb) / nb)
        for leg in range(out.shape[1]):
            acc = 0.0
            for i in range(n_lines):
                c = c_from[i, leg] + s * (c_to[i, leg] - c_from[i, leg])
                acc += c.real * z[i].real - c.imag * z[i].imag
            out[t, leg] = acc
            if abs(acc) > peak:
                peak = abs(acc)
        for i in range(n_lines):
            z[i] = z[i] * rot[i]
    return peak


@njit(cache=True)
def lsq_block(k0: int, accel: np.ndarray, f_uhz: np.ndarray, ka: int, kb: int,
              fs_uhz: int, hann: bool, proj: np.ndarray, moments: np.ndarray,
              z: np.ndarray, rot: np.ndarray) -> int:
    """The sufficient statistics of the joint line fit (proto.estimation) over the ticks
    of this block inside the window [ka, kb): per line proj += w x conj(exp(j w k / fs))
    (absolute phase), per channel moments += (w x, w x u, w x^2), u = (k - ka - (N - 1)
    / 2) / N; w = 1, or the Hann taper 0.5 - 0.5 cos(2 pi (k - ka) / N). Returns the
    ticks accumulated. proj (L, C) complex, moments (3, C) float."""
    lo = max(k0, ka)
    hi = min(k0 + accel.shape[0], kb)
    if hi <= lo:
        return 0
    anchor(f_uhz, lo, fs_uhz, z, rot)
    n = kb - ka
    mid = (n - 1) / 2.0
    ph = 2.0 * np.pi * ((lo - ka) % n) / n
    wz = np.cos(ph) + 1j * np.sin(ph)
    wrot = np.cos(2.0 * np.pi / n) + 1j * np.sin(2.0 * np.pi / n)
    for k in range(lo, hi):
        t = k - k0
        w = 0.5 - 0.5 * wz.real if hann else 1.0
        u = (k - ka - mid) / n
        for ch in range(accel.shape[1]):
            a = w * accel[t, ch]
            moments[0, ch] += a
            moments[1, ch] += a * u
            moments[2, ch] += a * accel[t, ch]
        for i in range(f_uhz.shape[0]):
            zr = w * z[i].real
            zi = -w * z[i].imag
            for ch in range(accel.shape[1]):
                a = accel[t, ch]
                proj[i, ch] += a * zr + 1j * (a * zi)
            z[i] = z[i] * rot[i]
        wz = wz * wrot
    return hi - lo


@njit(cache=True)
def block_peaks(accel: np.ndarray, out: np.ndarray) -> bool:
    """Per-column max |accel| into out (C,); False if any sample is not finite."""
    ok = True
    for ch in range(accel.shape[1]):
        out[ch] = 0.0
    for t in range(accel.shape[0]):
        for ch in range(accel.shape[1]):
            a = accel[t, ch]
            if not np.isfinite(a):
                ok = False
            elif abs(a) > out[ch]:
                out[ch] = abs(a)
    return ok


def to_uhz(freqs_hz: np.ndarray) -> np.ndarray:
    """Frequencies in Hz -> int64 micro-hertz (rounded)."""
    return np.round(np.asarray(freqs_hz, dtype=float) * UHZ).astype(np.int64)


def window_ticks(freqs_hz: np.ndarray, fs_hz: int, min_s: float, max_s: float) -> int:
    """A demodulation window (ticks) >= min_s holding an integer number of periods of every
    line, when one <= max_s exists; else round(min_s * fs) (small leakage accepted)."""
    f_uhz = to_uhz(freqs_hz)
    fs_uhz = fs_hz * UHZ
    common = 1
    for f in f_uhz:
        g = int(np.gcd(int(f), fs_uhz))
        per = fs_uhz // g  # ticks of the shortest integer-period, integer-tick window
        common = common * per // int(np.gcd(common, per))
        if common > max_s * fs_hz:
            return max(1, round(min_s * fs_hz))
    need = max(1, int(np.ceil(min_s * fs_hz / common)))
    return common * need


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel for the argument types the task
    uses, before the first block: a first jog or identification must not spend a few
    hundred ms compiling inside a 1 ms realtime task. Feedback arrays come read-only (as
    a message's accessor gives them) or writable (in-process loops)."""
    n, lines, legs = 4, 2, 6
    f_uhz = to_uhz(np.array([5.0, 20.0]))
    c = np.zeros((lines, legs), complex)
    z, rot = np.zeros(lines, complex), np.zeros(lines, complex)
    out = np.zeros((n, legs))
    synth_block(0, f_uhz, c, c, 0, 2, 5000 * UHZ, out[:2], z, rot)
    acc = np.zeros((lines, legs), complex)
    read_only = np.zeros((n, legs))
    read_only.flags.writeable = False
    for accel in (read_only, np.zeros((n, legs))):
        for hann in (False, True):
            lsq_block(0, accel, f_uhz, 0, n, 5000 * UHZ, hann, acc, np.zeros((3, legs)), z,
                      rot)
        block_peaks(accel, np.zeros(legs))
