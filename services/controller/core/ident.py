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
states give all 36 elements at every line. Each sub-block is demodulated window by
window; the spread across windows gives a noise estimate (it also catches transients
that have not died away) reported as a coherence-like ratio per element.
Lines: the band grid on k / period, a line at every test line's own frequency (it
replaces grid lines closer than a window bin) and lines around in-band modes (mode_lines,
on the window's fine grid); with any line off the base grid a window spans several base
periods (window_ticks) and the joint line fit separates them. A probe pass (six
sub-blocks at probe_fraction, one window each) measures the leg motion per N;
scale_to_limits turns down the lines (at the modes) whose worst-case sum of leg stroke or
speed would exceed stroke_fraction of the limits; the force stays within level * peak.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    window_ticks: int = 0  # multisine demodulation window; 0: one base period
    # multisine: test lines at an in-band mode, measured again by the stepped method
    # (one leg at a time at full budget) after the multisine, each step settling
    # refine_settle_ticks; the multisine's excitation there is held low by the limits
    refine_hz: np.ndarray | None = None
    refine_settle_ticks: int = 0
    refine_blend_ticks: int = 2500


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


def on_grid(freqs_hz: np.ndarray, df_hz: float) -> np.ndarray:
    """(n,) bool: which frequencies are whole multiples of df_hz (to 1e-9 of a bin)."""
    q = np.asarray(freqs_hz, float) / df_hz
    return np.abs(q - np.round(q)) < 1e-9


MODE_OFFSETS = (-4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0)  # in units of zeta_m f_m, see mode_lines


def mode_lines(band_hz: tuple[float, float], modes_hz: np.ndarray, zetas: np.ndarray,
               fine_df_hz: float) -> np.ndarray:
    """Extra multisine lines around the modes inside band_hz (Hz, sorted, distinct).

    The rule: for a mode at f_m with damping ratio zeta_m the half-power points sit at
    f_m (1 +/- zeta_m); lines go at f_m (1 + k zeta_m) for k in MODE_OFFSETS (the peak,
    the half-power points, twice and four times as far), plus the two lines bracketing
    f_m, all snapped to the fine grid k * fine_df_hz (so they stay orthogonal over a
    window of 1 / fine_df_hz) and kept inside the band. Where zeta_m f_m is below a
    fine bin, the snapped lines merge into the few fine-grid lines around the mode."""
    lo, hi = band_hz
    out: list[float] = []
    for f_m, z in zip(np.asarray(modes_hz, float), np.asarray(zetas, float), strict=True):
        if not lo <= f_m <= hi:
            continue
        cand = f_m * (1.0 + np.asarray(MODE_OFFSETS) * max(z, 0.0))
        snapped = np.round(cand / fine_df_hz) * fine_df_hz
        bracket = np.array([np.floor(f_m / fine_df_hz), np.ceil(f_m / fine_df_hz)]) * fine_df_hz
        out += [f for f in np.concatenate([snapped, bracket]) if lo <= f <= hi]
    return _distinct(np.array(out))


def _distinct(freqs_hz: np.ndarray) -> np.ndarray:
    """Sorted, with frequencies within 1 uHz of each other merged."""
    f = np.sort(np.asarray(freqs_hz, float))
    return f[np.concatenate([[True], np.diff(f) > 1e-6])] if f.size else f


def multisine_lines(grid_hz: np.ndarray, test_hz: np.ndarray | None, extra_hz: np.ndarray,
                    band_hz: tuple[float, float], min_sep_hz: float) -> np.ndarray:
    """The band grid and mode lines (extra_hz), plus a line at every test line's own
    frequency in the band (on the grid or not), which replaces any line closer than
    min_sep_hz (one window bin: two lines that close cannot be told apart)."""
    base = _distinct(np.concatenate([grid_hz, extra_hz]))
    if test_hz is None or len(test_hz) == 0:
        return base
    lo, hi = band_hz
    tests = _distinct(np.array([f for f in test_hz if lo - 1e-9 <= f <= hi + 1e-9]))
    if tests.size:
        near = np.abs(base[:, None] - tests[None, :]).min(axis=1) < min_sep_hz - 1e-9
        base = base[~near]
    return _distinct(np.concatenate([base, tests]))


def _measure_ticks(f_hz: float, cfg: IdentConfig, periods: int | None = None) -> int:
    want = max((periods or cfg.periods) / f_hz, cfg.min_measure_ticks / cfg.fs)
    return K.window_ticks(np.array([f_hz]), cfg.fs, want, cfg.max_window_ticks / cfg.fs)


def leg_motion_per_n(freqs_hz: np.ndarray, accel: np.ndarray, jacobian: np.ndarray
                     ) -> np.ndarray:
    """Largest leg displacement amplitude (m) per phasor: accel (n, 6, ...) SI -> (n, ...)."""
    w2 = (2 * np.pi * np.asarray(freqs_hz, float)) ** 2
    disp = -accel / w2.reshape((-1,) + (1,) * (accel.ndim - 1))
    result: np.ndarray = np.abs(np.einsum("ij,nj...->ni...", jacobian, disp)).max(axis=1)
    return result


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
    result: np.ndarray = np.exp(-2j * np.pi * np.outer(p, p) / 6)  # T[p, j]
    return result


def multisine_unit(freqs_hz: np.ndarray) -> np.ndarray:
    """Unit leg phasors per sub-block, (6 sub-blocks, n, 6 legs) complex: Schroeder phase
    of the line times the orthogonal code T[p, j]."""
    base = np.exp(1j * _schroeder(len(freqs_hz)))  # (n,)
    result: np.ndarray = base[None, :, None] * _code()[:, None, :]  # (p, n, j)
    return result


def multisine_peak_n(freqs_hz: np.ndarray, x: np.ndarray, fs: int, horizon_ticks: int
                     ) -> float:
    """Largest instantaneous leg force (N) of the phasors x (6, n, 6) over horizon_ticks
    from t = 0 (exact when the lines repeat within it: a base period or a window).

    Lines with whole cycles over the horizon (the multisine grid) go through one inverse
    FFT per sub-block and leg; others through the direct sum, all 36 signals in one matrix
    product per chunk. (The direct sum alone took 20-40 ms for 300 lines over 1 s: a
    Load in the realtime task stalled it past the plant's drive watchdog.)"""
    n_ticks = max(horizon_ticks, 1)
    cols = x.transpose(1, 0, 2).reshape(len(freqs_hz), -1)  # (n, p * leg)
    cycles = np.asarray(freqs_hz, float) * n_ticks / fs
    bins = np.rint(cycles)
    if len(cycles) and np.all(np.abs(cycles - bins) < 1e-9) and np.all(bins >= 0):
        spectrum = np.zeros((n_ticks, cols.shape[1]), complex)
        np.add.at(spectrum, bins.astype(int) % n_ticks, cols)
        wave = np.fft.ifft(spectrum, axis=0).real * n_ticks
        return float(np.abs(wave).max())
    peak, chunk = 0.0, 2500  # chunks: horizon * n complex would not fit for long sub-blocks
    for k0 in range(0, n_ticks, chunk):
        t = np.arange(k0, min(k0 + chunk, n_ticks)) / fs
        ph = np.exp(2j * np.pi * np.outer(t, freqs_hz))  # (chunk, n)
        peak = max(peak, float(np.abs((ph @ cols).real).max()))
    return peak


def multisine_excitation(freqs_hz: np.ndarray, fs: int, peak_force_n: float, level: float,
                         period_ticks: int) -> np.ndarray:
    """Leg phasors per sub-block, (6 sub-blocks, n, 6 legs) complex, N, scaled so that
    the largest instantaneous force over every sub-block is level * peak_force_n."""
    x = multisine_unit(freqs_hz)
    return x * (level * peak_force_n / multisine_peak_n(freqs_hz, x, fs, period_ticks))


def water_fill_cap(s: np.ndarray, budget: float) -> float:
    """The cap c with sum(min(s, c)) == budget (inf when sum(s) <= budget): clipping only
    the largest contributions keeps every other line at its full amplitude."""
    s = np.sort(np.asarray(s, float))[::-1]
    if s.sum() <= budget:
        return np.inf
    for k in range(1, len(s) + 1):
        c = (budget - s[k:].sum()) / k
        if c >= (s[k] if k < len(s) else 0.0):
            result: float = max(c, 0.0)
            return result
    return 0.0


def scale_to_limits(freqs_hz: np.ndarray, r_m_per_n: np.ndarray, amp_n: np.ndarray,
                    stroke_m: float, speed_m_s: float) -> np.ndarray:
    """Line amplitudes (n,) N, at most amp_n, whose worst-case leg stroke (sum over lines
    of amplitude * r_m_per_n, the largest leg displacement per N of each line over all
    sub-blocks) stays within stroke_m and the speed (the same with r * w) within
    speed_m_s. Only the lines that contribute most are turned down (water_fill_cap)."""
    r, amp = np.asarray(r_m_per_n, float), np.asarray(amp_n, float).copy()
    for per_n, budget in ((r, stroke_m), (r * 2 * np.pi * np.asarray(freqs_hz), speed_m_s)):
        share = amp * per_n
        cap = water_fill_cap(share, budget)
        with np.errstate(divide="ignore", invalid="ignore"):
            amp = np.where(share > cap, cap / per_n, amp)
    return amp


def multisine_plan(cfg: IdentConfig) -> Plan:
    """Orthogonal phase-coded multisine; returns an Frf (method "multisine"). With
    cfg.jacobian and finite limits the probe pass comes first (module docstring)."""
    f = cfg.freqs_hz
    n0, n_per = cfg.base_period_ticks, max(1, cfg.periods)
    nw = cfg.window_ticks or n0
    # peaks over one window (the period of grid and mode lines): a longer search for the
    # aperiodic off-grid lines would stall the task; level <= 0.8 leaves the margin
    horizon = nw
    x = multisine_excitation(f, cfg.fs, cfg.peak_force_n, cfg.level, horizon)
    unit = multisine_unit(f)
    amp_n = np.abs(x[0, :, 0])
    probe = cfg.jacobian is not None and np.isfinite(min(cfg.stroke_m, cfg.max_speed_m_s))
    first: list[Measurement] = []
    info: dict[str, object] = {}
    if probe:
        hp = yield from _multisine_pass(cfg, x * cfg.probe_fraction, 1, nw, "probe", first,
                                        True)
        x, r = _probed_excitation(cfg, hp, unit, amp_n, horizon)
        amp_n = np.abs(x[0, :, 0])
        info["probe_leg_disp_m_per_n"] = r.tolist()
    est, subs = yield from _multisine_run(cfg, x, n_per, nw, first, not probe)
    y = est.mean(axis=1).transpose(1, 2, 0)  # (n, dof, p)
    x_inv = np.linalg.inv(x.transpose(1, 2, 0))  # (n, p, leg)
    h_frf = y @ x_inv
    coh = None
    if n_per >= 2:
        var_y = est.var(axis=1, ddof=1).transpose(1, 2, 0) / n_per  # (n, dof, p)
        var_h = var_y @ (np.abs(x_inv) ** 2)
        mag2 = np.abs(h_frf) ** 2
        coh = mag2 / np.maximum(mag2 + var_h, 1e-300)
    lead = max(cfg.settle_ticks // 2, cfg.ramp_ticks) if probe else _first_lead(cfg)
    t_s = (subs[-1][-1].kb - first[0].ka + lead) / cfg.fs
    gaps = sum(h.gaps for hs in subs for h in hs)
    disp = max(peak_leg_disp_m(f, y[:, :, p], cfg.jacobian) for p in range(6))
    info.update(gaps=gaps, max_leg_disp_m=disp, amplitude_n=amp_n.tolist(),
                window_s=nw / cfg.fs)
    if cfg.refine_hz is not None and len(cfg.refine_hz):
        step = yield from stepped_plan(replace(
            cfg, freqs_hz=np.sort(cfg.refine_hz), settle_ticks=cfg.refine_settle_ticks,
            periods=20, blend_ticks=cfg.refine_blend_ticks, taper="hann"))
        at = np.searchsorted(f, step.freqs_hz)
        h_frf[at] = step.h
        if coh is not None:
            coh[at] = 1.0  # measured again, one leg at a time (no multisine spread)
        t_s += step.emulated_s
        info.update(refined_hz=step.freqs_hz.tolist(), max_leg_disp_m=max(
            disp, float(step.info["max_leg_disp_m"])))
    return Frf(f, h_frf, "multisine", emulated_s=t_s, coherence=coh, info=info)


def _probed_excitation(cfg: IdentConfig, h_probe: np.ndarray, unit: np.ndarray,
                       amp_n: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The main pass's phasors (6, n, 6) N from the probe's H (n, 6, 6), and each line's
    largest leg displacement per N (n,) m: scale_to_limits, then <= level * peak."""
    f = cfg.freqs_hz
    assert cfg.jacobian is not None  # multisine_plan probes only with a Jacobian
    r = leg_disp_per_n(f, h_probe, unit, cfg.jacobian).max(axis=(0, 2))
    lost = ~np.isfinite(r)  # a window lost to gaps: assume the worst measured line
    r[lost] = np.nanmax(r, initial=0.0) if not lost.all() else 0.0
    amp = scale_to_limits(f, r, amp_n, cfg.stroke_fraction * cfg.stroke_m,
                          cfg.stroke_fraction * cfg.max_speed_m_s)
    amp[lost] = np.minimum(amp[lost], cfg.probe_fraction * amp.max(initial=0.0))
    x = amp[None, :, None] * unit
    peak = multisine_peak_n(f, x, cfg.fs, horizon)
    return x * min(1.0, cfg.level * cfg.peak_force_n / max(peak, 1e-12)), r


def leg_disp_per_n(freqs_hz: np.ndarray, h: np.ndarray, unit: np.ndarray,
                   jacobian: np.ndarray) -> np.ndarray:
    """|leg displacement| (6 sub-blocks, n, 6 legs), m per N of line amplitude, of the unit
    multisine phasors unit (6, n, 6) through H (n, 6, 6): |J (-H x) / w^2|."""
    w2 = (2 * np.pi * np.asarray(freqs_hz, float)) ** 2
    acc = np.einsum("nij,pnj->pni", h, unit)  # (p, n, dof)
    result: np.ndarray = np.abs(np.einsum("li,pni->pnl", jacobian, -acc / w2[None, :, None]))
    return result


def _multisine_pass(cfg: IdentConfig, x: np.ndarray, n_per: int, nw: int, what: str,
                    first: list[Measurement], from_rest: bool) -> Plan:
    """One pass of six sub-blocks at phasors x; H (n, 6, 6) from the window means."""
    est, _ = yield from _multisine_run(cfg, x, n_per, nw, first, from_rest, what)
    y = est.mean(axis=1).transpose(1, 2, 0)
    return y @ np.linalg.inv(x.transpose(1, 2, 0))


def _multisine_run(cfg: IdentConfig, x: np.ndarray, n_per: int, nw: int,
                   first: list[Measurement], from_rest: bool, what: str = "") -> Plan:
    """Yield the six sub-blocks (n_per windows of nw ticks each after the settle; the
    probe settles half as long) and, for the main pass, the ramp down; the window
    estimates (p, r, n, dof) and the handles. first collects the very first handle."""
    f = cfg.freqs_hz
    subs: list[list[Measurement]] = []
    for p in range(6):
        blend = cfg.ramp_ticks if p == 0 and from_rest else cfg.blend_ticks
        settle = max(cfg.settle_ticks // 2 if what else cfg.settle_ticks, blend)
        wins = [Window(settle + r * nw, nw, f, "ident") for r in range(n_per)]
        label = f"multisine {what + ' ' if what else ''}sub-block {p + 1}/6"
        hs = yield Segment(f, x[p], blend, settle + n_per * nw, wins, label=label,
                           progress=0.0 if what else p / 6)
        subs.append(hs)
        if not first:
            first.append(hs[0])
    if not what:
        yield _ramp_down(cfg, "multisine")
    yield Wait([h for hs in subs for h in hs])
    return np.array([[h.phasors for h in hs] for hs in subs]), subs
