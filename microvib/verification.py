"""Verification of a run against what really happened: the pure part of `microvib verify`.

Nothing here trusts the pipeline's own numbers. From a run's recording it takes the raw
channels (V) and the simulated plant's true noise-free acceleration at O, and computes,
with code of its own (no call into proto.estimation or the DAQ):
- an independent estimate of every line: calibrate with the recorded nominal
  sensitivities, reduce to 6-DOF by weighted least squares on the recorded geometry, fit
  all lines with DC and drift by `numpy.linalg.lstsq` over the result's window;
- the true amplitude of every line: the same fit on the true acceleration;
and checks the reported results against both (`check_run`).

Random cases (`random_spec`) are what a test engineer writes: 1 to 8 lines at arbitrary
frequencies with several decimals, mixed translational and rotational axes, amplitudes
from near the noise floor to near the actuator limits (scaled with the rig's model FRF),
and on a rig with modes in the band, lines at and next to those modes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from microvib.proto import messages as m

AXES = ("x", "y", "z", "rx", "ry", "rz")
G0 = 9.80665e-3  # 1 mg in m/s^2
MRAD = 1e-3
FS = 5000
SCALE = np.array([G0] * 3 + [MRAD] * 3)  # SI per operator unit (mg, mrad/s^2)
OUTLIER_U = 4.0  # a single axis beyond this many stated uncertainties fails the run
HARMONICS = 3  # the pipeline's default fit_harmonics / lines_harmonics
INTERMOD_NEAR_HZ = 2.0  # the pipeline's (proto.estimation.INTERMOD_NEAR_HZ, _MIN_SEP_HZ)
INTERMOD_MIN_SEP_HZ = 0.5
INTERMOD_MIN_SEP_BINS = 0.25  # (proto.estimation.INTERMOD_MIN_SEP_BINS)
UNIT = ("x_mg", "y_mg", "z_mg", "rx_mrad_s2", "ry_mrad_s2", "rz_mrad_s2")


# --- random cases ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RigModel:
    """What the case generator needs of a rig: band_hz, modes_hz, the model FRF
    h(f) -> (n, 6, 6) SI per N, the Jacobian (6, 6), peak and continuous force N,
    stroke m, and the lowest modal decay time tau_s (for the settle time)."""

    name: str
    band_hz: tuple[float, float]
    modes_hz: tuple[float, ...]
    frf: object
    jacobian: np.ndarray
    peak_force_n: float
    continuous_force_n: float
    stroke_m: float
    max_speed_m_s: float
    tau_s: float


def _frequencies(rng: np.random.Generator, model: RigModel, n: int) -> list[float]:
    lo, hi = model.band_hz
    out: list[float] = []
    for _ in range(200 * n):
        if len(out) == n:
            break
        if model.modes_hz and rng.random() < 0.35:  # at or next to an in-band mode
            f = float(rng.choice(model.modes_hz)) * (1 + rng.uniform(-0.06, 0.06))
        else:
            f = float(np.exp(rng.uniform(np.log(lo * 1.01), np.log(hi * 0.97))))
        f = round(f, int(rng.integers(2, 5)))
        if lo <= f <= hi and all(abs(f - g) >= 0.6 for g in out):
            out.append(f)
    return sorted(out)


def leg_loads(model: RigModel, freqs: np.ndarray, targets_si: np.ndarray
               ) -> tuple[float, float, float, float]:
    """Predicted peak force, RMS force, peak stroke and peak speed of a drive that
    produces targets (L, 6) complex SI, from the model FRF (worst-phase sums)."""
    h = np.asarray(model.frf(freqs))  # type: ignore[operator]
    f = np.einsum("lij,lj->li", np.linalg.pinv(h), targets_si)  # (L, 6) N
    disp = -targets_si / ((2 * np.pi * freqs) ** 2)[:, None]
    legs = np.abs(disp @ model.jacobian.T)  # (L, 6) m
    peak = float(np.abs(f).sum(axis=0).max())
    rms = float(np.sqrt((np.abs(f) ** 2).sum(axis=0) / 2).max())
    stroke = float(legs.sum(axis=0).max())
    speed = float((legs * (2 * np.pi * freqs)[:, None]).sum(axis=0).max())
    return peak, rms, stroke, speed


def random_spec(rng: np.random.Generator, model: RigModel, name: str,
                method: str = "stepped") -> dict[str, object]:
    """One random test spec (as the TOML/JSON dict a user writes) for `model`."""
    freqs = np.array(_frequencies(rng, model, int(rng.integers(1, 9))))
    amp = np.zeros((len(freqs), 6))
    for i in range(len(freqs)):
        axes = rng.choice(6, size=int(rng.integers(1, 4)), replace=False)
        for a in axes:  # log-uniform over four decades, translational vs rotational
            top = 30.0 if a < 3 else 3000.0  # mg, mrad/s^2
            amp[i, a] = top * 10 ** rng.uniform(-4.3, 0.0)
    phases = np.exp(1j * rng.uniform(0, 2 * np.pi, amp.shape))
    peak, rms, stroke, speed = leg_loads(model, freqs, amp * SCALE * phases)
    use = max(peak / model.peak_force_n, rms / model.continuous_force_n,
              stroke / model.stroke_m, speed / model.max_speed_m_s)
    # near the limits, not beyond: the worst-phase prediction at up to 60 % of a limit
    top_use = rng.uniform(0.2, 0.6)
    if use > top_use:
        amp *= top_use / use
    lines = []
    for i, f in enumerate(freqs):
        line: dict[str, float] = {"freq_hz": float(f)}
        for a in range(6):
            if amp[i, a] > 0:
                line[UNIT[a]] = float(f"{amp[i, a]:.4g}")
        lines.append(line)
    # the suspension modes' ring-down after the ramp: 7 decay times to settle
    settle = round(float(np.clip(7 * model.tau_s, 3.0, 12.0)), 1)
    ident_settle = round(float(np.clip(4 * model.tau_s, 2.0, 8.0)), 1)
    return {"name": name, "ramp_s": 2.0, "settle_s": settle, "dwell_s": 2.0,
            "alarm_pct": 5.0, "abort_pct": 30.0,
            "identification": {"method": method, "level": 0.2, "settle_s": ident_settle,
                               "periods": 20},
            "lines": lines}


# --- independent estimates from a recording ------------------------------------------------


def reduce_channels(volts: np.ndarray, position_m: np.ndarray, direction: np.ndarray,
                    sensitivity: np.ndarray, noise_density: np.ndarray) -> np.ndarray:
    """(n, 6) acceleration at O from raw channels (n, C) V: calibration with the nominal
    sensitivities, then weighted least squares on rows [d, r x d]."""
    acc = volts / sensitivity[None, :]
    g = np.hstack([direction, np.cross(position_m, direction)])
    w = 1.0 / noise_density if np.all(noise_density > 0) else np.ones(len(sensitivity))
    sol, *_ = np.linalg.lstsq(g * w[:, None], (acc * w[None, :]).T, rcond=None)
    return sol.T


def fit_phasors(x: np.ndarray, k: np.ndarray, freqs_hz: np.ndarray, taper: str = "rect"
                ) -> np.ndarray:
    """(L, C) complex phasors (cosine reference at t = k / fs) of lines freqs_hz in x (n, C)
    at ticks k (n,), fitted with DC and a linear drift by numpy's (weighted: taper "hann")
    least squares. Phases in exact integer arithmetic on the micro-hertz grid."""
    f_uhz = np.round(np.asarray(freqs_hz) * 1e6).astype(np.int64)
    fs_uhz = FS * 1_000_000
    kk = k.astype(np.int64)
    cols = []
    for f in f_uhz:
        ph = 2 * np.pi * ((int(f) * (kk % fs_uhz)) % fs_uhz) / fs_uhz
        cols += [np.cos(ph), -np.sin(ph)]
    t = (kk - kk[0]) / max(1, len(kk))
    a = np.column_stack([*cols, np.ones(len(kk)), t])
    n = len(kk)
    w = np.sqrt(0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)) if taper == "hann" \
        else np.ones(n)
    theta, *_ = np.linalg.lstsq(a * w[:, None], x * w[:, None], rcond=None)
    return theta[0:-2:2] + 1j * theta[1:-2:2]


# --- the checks ------------------------------------------------------------------------------


@dataclass
class LineCheck:
    """One axis at one line. SI amplitudes; u the stated standard uncertainty."""

    freq_hz: float
    axis: str
    target: float
    reported: float
    u: float
    independent: float
    truth: float
    status: str
    ref: float  # the target, or the off-axis reference for a zero-target axis

    @property
    def z(self) -> float:
        """|reported - truth| in stated standard uncertainties."""
        return abs(self.reported - self.truth) / self.u if self.u > 0 else np.inf

    @property
    def true_error_pct(self) -> float:
        """The delivered motion against the target, % (off-axis: % of the reference)."""
        if self.target > 0:
            return 100 * (self.truth - self.target) / self.target
        return 100 * self.truth / self.ref


@dataclass
class RunCheck:
    """The verdicts and figures of one run; `failures` says what did not hold."""

    name: str
    lines: list[LineCheck] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    status: str = ""


def _with_harmonics(freqs_hz: np.ndarray, order: int = HARMONICS,
                    window_s: float | None = None) -> np.ndarray:
    """The lines, then what the pipeline fits beside them: their harmonics 2..order below
    Nyquist and the sums and differences of two lines within INTERMOD_NEAR_HZ of a line
    but at least INTERMOD_MIN_SEP_HZ from every line, not a harmonic (at most as many as
    lines, the nearest to a line first); in a window of window_s also the nearer ones at
    least INTERMOD_MIN_SEP_BINS / window_s from every line and every frequency taken
    before them (at most as many as lines, the nearest first)."""
    lines = [float(f) for f in freqs_hz]
    harm = sorted({round(n * f, 6) for f in lines for n in range(2, order + 1)
                   if n * f < FS / 2 and all(abs(n * f - g) > 1.5e-6 for g in lines)})
    prods: dict[float, float] = {}  # product -> distance to the nearest line
    for i, a in enumerate(lines):
        for b in lines[i + 1:]:
            for p in (round(a + b, 6), round(abs(a - b), 6)):
                if 0.5 < p < FS / 2 and all(abs(p - g) > 1.5e-6 for g in harm):
                    prods[p] = min(abs(p - f) for f in lines)
    by_distance = sorted(prods, key=lambda q: (prods[q], q))
    near = [p for p in by_distance if INTERMOD_MIN_SEP_HZ <= prods[p] < INTERMOD_NEAR_HZ]
    taken = near[:len(lines)] if order >= 2 else []
    sep = INTERMOD_MIN_SEP_BINS / window_s if window_s else INTERMOD_MIN_SEP_HZ
    close: list[float] = []
    for p in by_distance if order >= 2 and sep < INTERMOD_MIN_SEP_HZ else []:
        if len(close) < len(lines) and sep <= prods[p] < INTERMOD_MIN_SEP_HZ and \
                all(abs(p - g) >= sep for g in harm + taken + close):
            close.append(p)
    return np.concatenate([freqs_hz, sorted(harm + taken + close)])


def line_truths(rec: dict[str, np.ndarray], freqs_hz: np.ndarray, ka: int, n: int,
                taper: str = "rect") -> tuple[np.ndarray, np.ndarray]:
    """(independent estimate from raw channels, truth), both (L, 6) complex, over the
    window [ka, ka + n), the lines fitted with their harmonics 2 and 3 and the near
    sums and differences as the pipeline does (`_with_harmonics`). rec: the recording's
    arrays (see `verify.read_recording`)."""
    sel = (rec["k"] >= ka) & (rec["k"] < ka + n)
    if sel.sum() != n:
        raise ValueError(f"recording holds {int(sel.sum())} of the window's {n} ticks")
    acc = reduce_channels(rec["volts"][sel], rec["position_m"], rec["direction"],
                          rec["sensitivity"], rec["noise_density"])
    tsel = (rec["k_true"] >= ka) & (rec["k_true"] < ka + n)
    fitted, lines = _with_harmonics(freqs_hz, window_s=n / FS), len(freqs_hz)
    return (fit_phasors(acc, rec["k"][sel], fitted, taper)[:lines],
            fit_phasors(rec["truth"][tsel], rec["k_true"][tsel], fitted, taper)[:lines])


def _ref(targets: np.ndarray, a: int, radius_m: float = 0.15) -> float:
    t, r = targets[:3].max(), targets[3:].max()
    if a < 3:
        return t if t > 0 else r * radius_m
    return r if r > 0 else t / radius_m


def check_run(name: str, results: list[m.LineResult], rec: dict[str, np.ndarray],
              alarm_pct: float) -> RunCheck:
    """Check one run's final result rows (every axis of every line, SI, as the controller
    published them) against the independent estimate and the truth."""
    out = RunCheck(name)
    freqs = np.array(sorted({r.freq_hz for r in results}))
    ka, n = results[0].window_k0, round(results[0].window_s * FS)
    indep, truth = line_truths(rec, freqs, ka, n, results[0].window_taper or "rect")
    by_f = {f: i for i, f in enumerate(freqs)}
    targets = np.zeros((len(freqs), 6))
    for r in results:
        targets[by_f[r.freq_hz], AXES.index(r.axis)] = r.target
    for r in results:
        i, a = by_f[r.freq_hz], AXES.index(r.axis)
        out.lines.append(LineCheck(float(freqs[i]), r.axis, r.target, r.actual,
                                   r.uncertainty, abs(indep[i, a]), abs(truth[i, a]),
                                   r.status, _ref(targets[i], a)))
    _judge(out, alarm_pct)
    return out


def _judge(out: RunCheck, alarm_pct: float) -> None:
    """The acceptance points per axis:
    - the reported amplitude is what the raw channels give (independent reduction + fit);
    - no alarm or abort where the true motion is inside the alarm band;
    - the reported error within 1 % of the target, or within OUTLIER_U u where the noise
      does not allow 1 % (an off-axis residual: of zero, 1 % of its reference);
    - the true motion lies within its stated uncertainty of the target (OUTLIER_U u, or 1 %).
    A 3 u bound per axis would fail 0.27 % of honest Gaussian estimates, several times in
    a suite of thousands of axes: the run fails beyond 4 u, and how many lie beyond 2 u and
    3 u is reported (`verify.summarise`).
    The stated uncertainty's honesty (how often |reported - truth| > 2 u) is a figure
    over many runs, see `verify.summarise`."""
    for c in out.lines:
        where = f"{c.freq_hz:g} Hz {c.axis}"
        if abs(c.reported - c.independent) > 1e-3 * max(c.ref, c.u, 1e-12):
            out.failures.append(f"{where}: reported {c.reported:.6g} but the raw channels "
                                f"give {c.independent:.6g}")
        if c.status in ("alarm", "abort") and abs(c.true_error_pct) <= alarm_pct:
            out.failures.append(f"{where}: false {c.status} (true error "
                                f"{c.true_error_pct:+.3f} %)")
        wanted = c.target if c.target > 0 else 0.0
        dev = abs(c.reported - wanted)
        if dev > max(OUTLIER_U * c.u, 0.01 * c.ref):
            out.failures.append(f"{where}: reported deviation {dev:.3g} > {OUTLIER_U:g} u "
                                f"({c.u:.3g}) and > 1 % of {c.ref:.3g}")
        true_dev = abs(c.truth - wanted)
        if true_dev > max(0.01 * c.ref, OUTLIER_U * c.u):
            out.failures.append(f"{where}: true motion {c.truth:.4g} is {true_dev / c.u:.1f} u "
                                f"from {wanted:.4g} (u {c.u:.3g})")
