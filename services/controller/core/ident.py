"""FRF identification plans (generators driven by the Engine).

stepped (the paper's eq. 10-13): one leg at a time, a sine at each line; crossfade from
the previous sine, settle, demodulate an integer number of periods; H[:, j] = A / f.
The excitation keeps the legs inside their stroke: near the suspension modes a leg
force of level * peak moves a leg far more than the tests do (paper rig, 5 Hz: 0.17 mm
per N, so 9 N is 1.6 mm of the +/-2 mm stroke, and the blend transients then hit the
end stops, whose impacts corrupt H by up to 170 % and leave the platform ringing).
So a short probe pass (leg 1 at every line at probe_fraction of the level) measures the
leg displacement per N, J (-A / w^2) / f, and each line's amplitude is the largest that
keeps the predicted leg displacement and speed within stroke_fraction of the limits.
The windows are Hann-tapered by default (taper): the suspension modes (1.6-4.2 Hz,
3.5-7 % damping, ring-down times up to 2.8 s) still ring after a short settle, and a
rectangular window leaks a 4.15 Hz ring into a 5 Hz estimate ten times more.
Both methods report the largest steady-state leg motion (info["max_leg_disp_m"]); the
PLC refuses an FRF measured beyond its stroke check (end-stop contact).

multisine (beyond the paper): all six legs at once, the same lines on every leg with
Schroeder phases, in six sub-blocks phase-coded by the orthogonal 6x6 DFT code
T[p, j] = exp(-2 pi i p j / 6). In sub-block p the response at line m is
Y[:, p] = H X[:, p], X[j, p] = U_j T[p, j], so H = Y X^-1 with cond(X) = 1: six steady
states give all 36 elements at every line. Each sub-block is demodulated period by
period; the spread across periods gives a noise estimate (it also catches transients
that have not died away) reported as a coherence-like ratio per element.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microvib.controller.core import kernels as K
from microvib.controller.core.engine import Measurement, Plan, Segment, Wait, Window
from microvib.controller.core.frf import Frf


@dataclass(frozen=True)
class IdentConfig:
    """Everything a plan needs, in ticks and N. freqs_hz (n,) the lines to identify."""

    freqs_hz: np.ndarray
    fs: int
    peak_force_n: float
    level: float
    settle_ticks: int
    periods: int
    blend_ticks: int
    min_measure_ticks: int
    max_window_ticks: int
    ramp_ticks: int
    base_period_ticks: int = 5000
    quiet_ticks: int = 0
    jacobian: np.ndarray | None = None  # (6, 6) leg rate per pose rate; None: no probe
    stroke_m: float = np.inf
    max_speed_m_s: float = np.inf
    stroke_fraction: float = 0.25
    probe_fraction: float = 0.1
    taper: str = "rect"  # demodulation window of the stepped method (engine.Window)


def band_grid(band_hz: tuple[float, float], n_lines: int, period_s: float,
              extra_hz: np.ndarray | None = None) -> np.ndarray:
    """>= n_lines log-spaced lines over band_hz on the grid k / period_s, plus extra lines
    that fall on the grid (test lines), sorted and distinct."""
    df = 1.0 / period_s
    lo, hi = band_hz
    n = n_lines
    while True:
        raw = np.geomspace(lo, hi, n)
        grid = np.unique(np.clip(np.round(raw / df) * df, np.ceil(lo / df) * df,
                                 np.floor(hi / df) * df))
        if len(grid) >= n_lines or n > 50 * n_lines:
            break
        n += 1
    if extra_hz is not None:
        on = [f for f in extra_hz if abs(f / df - round(f / df)) < 1e-9 and lo <= f <= hi]
        grid = np.unique(np.concatenate([grid, on]))
    return grid


def _measure_ticks(f_hz: float, cfg: IdentConfig, periods: int | None = None) -> int:
    want = max((periods or cfg.periods) / f_hz, cfg.min_measure_ticks / cfg.fs)
    return K.window_ticks(np.array([f_hz]), cfg.fs, want, cfg.max_window_ticks / cfg.fs)


def leg_motion_per_n(freqs_hz: np.ndarray, accel: np.ndarray, jacobian: np.ndarray
                     ) -> np.ndarray:
    """Largest leg displacement amplitude (m) per phasor: accel (n, 6, ...) SI -> (n, ...)."""
    w2 = (2 * np.pi * np.asarray(freqs_hz, float)) ** 2
    disp = -accel / w2.reshape((-1,) + (1,) * (accel.ndim - 1))
    return np.abs(np.einsum("ij,nj...->ni...", jacobian, disp)).max(axis=1)


def peak_leg_disp_m(freqs_hz: np.ndarray, accel: np.ndarray, jacobian: np.ndarray | None
                    ) -> float:
    """Worst-phase peak leg displacement (m) of one excitation that produced the line
    responses accel (n, 6) SI: the sum over lines of |J (-A / w^2)|, largest leg."""
    if jacobian is None:
        return float("nan")
    w2 = (2 * np.pi * np.asarray(freqs_hz, float)) ** 2
    return float(np.abs(jacobian @ (-accel / w2[:, None]).T).sum(axis=1).max())


def _probe_amplitudes(cfg: IdentConfig, amp_max: float) -> Plan:
    """Probe pass (leg 1 at every line, low level); the safe amplitude per line (n,), N."""
    n_lines = len(cfg.freqs_hz)
    if cfg.jacobian is None or not np.isfinite(min(cfg.stroke_m, cfg.max_speed_m_s)):
        return np.full(n_lines, amp_max), np.full(n_lines, np.nan), None
    a_p = amp_max * cfg.probe_fraction
    handles: list[Measurement] = []
    k_begin = None
    for m, f in enumerate(cfg.freqs_hz):
        coeffs = np.zeros((1, 6), complex)
        coeffs[0, 0] = a_p
        blend = cfg.ramp_ticks if m == 0 else cfg.blend_ticks
        settle = max(blend, cfg.settle_ticks // 2)
        n = _measure_ticks(f, cfg, min(cfg.periods, 10))
        (h,) = yield Segment(np.array([f]), coeffs, blend, settle + n,
                             [Window(settle, n, np.array([f]), "ident", cfg.taper)],
                             label=f"stepped probe {f:g} Hz", progress=0.0)
        handles.append(h)
        k_begin = h.ka - settle if k_begin is None else k_begin
    yield Wait(handles)
    y = np.array([h.phasors[0] for h in handles])  # (n, 6)
    d_per_n = leg_motion_per_n(cfg.freqs_hz, y, cfg.jacobian) / a_p  # m per N
    v_per_n = d_per_n * 2 * np.pi * cfg.freqs_hz
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = np.minimum(cfg.stroke_fraction * cfg.stroke_m / d_per_n,
                         cfg.stroke_fraction * cfg.max_speed_m_s / v_per_n)
    lim = np.where(np.isfinite(lim) & (lim > 0), lim, a_p)  # a lost probe: probe level
    return np.minimum(amp_max, lim), d_per_n, k_begin


def stepped_plan(cfg: IdentConfig) -> Plan:
    """The paper's method; returns an Frf (method "stepped")."""
    amp_max = cfg.level * cfg.peak_force_n
    amps, d_per_n, k_begin = yield from _probe_amplitudes(cfg, amp_max)
    handles: list[tuple[int, int, Measurement]] = []
    n_steps = 6 * len(cfg.freqs_hz)
    probed = k_begin is not None
    for leg in range(6):
        for m, f in enumerate(cfg.freqs_hz):
            coeffs = np.zeros((1, 6), complex)
            coeffs[0, leg] = amps[m]
            blend = cfg.ramp_ticks if not handles and not probed else cfg.blend_ticks
            settle = max(cfg.settle_ticks, blend)
            n = _measure_ticks(f, cfg)
            seg = Segment(np.array([f]), coeffs, blend, settle + n,
                          [Window(settle, n, np.array([f]), "ident", cfg.taper)],
                          label=f"stepped leg {leg + 1} {f:g} Hz",
                          progress=len(handles) / n_steps)
            (h,) = yield seg
            handles.append((leg, m, h))
            k_begin = h.ka - settle if k_begin is None else k_begin
    yield _ramp_down(cfg, "stepped")
    yield Wait([h for _, _, h in handles])
    h_frf = np.zeros((len(cfg.freqs_hz), 6, 6), complex)
    for leg, m, h in handles:
        h_frf[m, :, leg] = h.phasors[0] / amps[m]
    t_s = (handles[-1][2].kb - k_begin) / cfg.fs
    gaps = sum(h.gaps for _, _, h in handles)
    disp = max(peak_leg_disp_m(cfg.freqs_hz[m:m + 1], h.phasors, cfg.jacobian)
               for _, m, h in handles)
    return Frf(cfg.freqs_hz, h_frf, "stepped", emulated_s=t_s, info={
        "gaps": gaps, "amplitude_n": amps.tolist(), "leg_disp_m_per_n": d_per_n.tolist(),
        "max_leg_disp_m": disp})


def _ramp_down(cfg: IdentConfig, method: str) -> Segment:
    """To zero, then hold quiet so the suspension modes ring down before the next run."""
    return Segment(np.zeros(0), np.zeros((0, 6), complex), cfg.ramp_ticks,
                   cfg.ramp_ticks + cfg.quiet_ticks, label=f"{method} ramp down", progress=1.0)


def _first_lead(cfg: IdentConfig) -> int:
    return max(cfg.settle_ticks, cfg.ramp_ticks)


def _schroeder(n: int) -> np.ndarray:
    m = np.arange(n)
    return -np.pi * m * (m - 1) / n


def _code() -> np.ndarray:
    p = np.arange(6)
    return np.exp(-2j * np.pi * np.outer(p, p) / 6)  # T[p, j]


def multisine_excitation(freqs_hz: np.ndarray, fs: int, peak_force_n: float, level: float,
                         period_ticks: int) -> np.ndarray:
    """Leg phasors per sub-block, (6 sub-blocks, n, 6 legs) complex, N, scaled so that
    the largest instantaneous force over every sub-block is level * peak_force_n."""
    base = np.exp(1j * _schroeder(len(freqs_hz)))  # (n,)
    x = base[None, :, None] * _code()[:, None, :]  # (p, n, j)
    t = np.arange(period_ticks) / fs
    ph = np.exp(2j * np.pi * np.outer(t, freqs_hz))  # (N0, n)
    peak = max(np.abs((ph @ x[p]).real).max() for p in range(6))
    return x * (level * peak_force_n / peak)


def multisine_plan(cfg: IdentConfig) -> Plan:
    """Orthogonal phase-coded multisine; returns an Frf (method "multisine")."""
    f = cfg.freqs_hz
    x = multisine_excitation(f, cfg.fs, cfg.peak_force_n, cfg.level, cfg.base_period_ticks)
    n0, n_per = cfg.base_period_ticks, max(1, cfg.periods)
    subs: list[list[Measurement]] = []
    for p in range(6):
        blend = cfg.ramp_ticks if p == 0 else cfg.blend_ticks
        settle = max(cfg.settle_ticks, blend)
        wins = [Window(settle + r * n0, n0, f, "ident") for r in range(n_per)]
        hs = yield Segment(f, x[p], blend, settle + n_per * n0, wins,
                           label=f"multisine sub-block {p + 1}/6", progress=p / 6)
        subs.append(hs)
    yield _ramp_down(cfg, "multisine")
    yield Wait([h for hs in subs for h in hs])
    est = np.array([[h.phasors for h in hs] for hs in subs])  # (p, r, n, dof)
    y = est.mean(axis=1).transpose(1, 2, 0)  # (n, dof, p)
    xm = x.transpose(1, 2, 0)  # (n, leg, p)
    x_inv = np.linalg.inv(xm)  # (n, p, leg)
    h_frf = y @ x_inv
    coh = None
    if n_per >= 2:
        var_y = est.var(axis=1, ddof=1).transpose(1, 2, 0) / n_per  # (n, dof, p)
        var_h = var_y @ (np.abs(x_inv) ** 2)
        mag2 = np.abs(h_frf) ** 2
        coh = mag2 / np.maximum(mag2 + var_h, 1e-300)
    t_s = (subs[-1][-1].kb - subs[0][0].ka + _first_lead(cfg)) / cfg.fs
    gaps = sum(h.gaps for hs in subs for h in hs)
    disp = max(peak_leg_disp_m(f, y[:, :, p], cfg.jacobian) for p in range(6))
    return Frf(f, h_frf, "multisine", emulated_s=t_s, coherence=coh,
               info={"gaps": gaps, "max_leg_disp_m": disp})
