"""Run bookkeeping for the PLC: uids, run documents, results messages, limits of a run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from microvib.controller.core.drive import Bands, LineEval, evaluate, verdict, worst_status
from microvib.controller.core.frf import Frf
from microvib.controller.core.settings import PlcSettings
from microvib.proto import estimation as est
from microvib.proto.messages import ChannelInfo, ResultsMsg, RunDoc
from microvib.proto.sweepspec import AnySpec
from microvib.proto.testspec import MG_M_S2, MRAD, TestSpec


@dataclass
class Run:
    """One identification or test run: its documents share `uid`."""

    uid: str
    kind: str  # "identification" | "test"
    name: str
    k_start: int
    freqs_hz: np.ndarray
    spec: AnySpec | None = None
    targets: np.ndarray | None = None
    alarmed: set[str] = field(default_factory=set)
    iterations: int = 0


def run_uid(name: str, counter: int, k: int) -> str:
    """Deterministic: the same test, counter and tick give the same uid (for tests; a
    service times its uids (shell/service.py): a restarted controller repeats these)."""
    return f"{name}-{counter:04d}-k{k}"


def start_doc(run: Run, metadata: dict[str, object]) -> RunDoc:
    spec_json = run.spec.model_dump_json() if run.spec is not None else ""
    meta = {"kind": run.kind, "lines_hz": [float(f) for f in run.freqs_hz], **metadata}
    return RunDoc(kind="start", run_uid=run.uid, k=run.k_start,
                  test_name=run.name, spec_json=spec_json, metadata=meta)


def stop_doc(run: Run, k: int, exit_status: str, reason: str, fs: int) -> RunDoc:
    return RunDoc(kind="stop", run_uid=run.uid, k=k,
                  test_name=run.name, exit_status=exit_status, reason=reason,
                  metadata={"kind": run.kind, "emulated_s": (k - run.k_start) / fs})


def channel_budget(channels: list[ChannelInfo]) -> est.CalibrationBudget | None:
    """The calibration budget of the plant's channel table, or None when the
    table states no tolerances. The reduction is the DAQ's (noise-weighted least squares
    over all channels, proto.estimation.reduction_matrix)."""
    pos = np.array([c.position_m for c in channels], float)
    d = np.array([c.direction for c in channels], float)
    s_tol = np.array([c.sensitivity_tol_rel for c in channels], float)
    a_tol = np.array([c.alignment_tol_rad for c in channels], float)
    if len(channels) < 6 or not (np.any(s_tol > 0) or np.any(a_tol > 0)):
        return None
    nd = np.array([c.noise_density_m_s2_rthz for c in channels], float)
    try:
        p = est.reduction_matrix(pos, d, est.noise_weights(nd))
    except np.linalg.LinAlgError:
        return None
    return est.calibration_budget(p, pos, d, s_tol, a_tol)


def total_uncertainty(u_noise: np.ndarray, phasors: np.ndarray,
                      cal_budget: est.CalibrationBudget | None) -> np.ndarray:
    """(L, 6) standard uncertainty of each amplitude: the fit's noise part and the
    channels' calibration part (proto.estimation.calibration_budget), root sum of squares."""
    u: np.ndarray = np.nan_to_num(np.asarray(u_noise, float), nan=np.inf)
    if cal_budget is None:
        return u
    result: np.ndarray = np.hypot(u, cal_budget.uncertainty(np.nan_to_num(phasors)))
    return result


def evaluate_run(run: Run, measured: np.ndarray, uncertainty: np.ndarray,
                 settings: PlcSettings, span: tuple[int, int] = (0, 0), fs: int = 5000,
                 taper: str = "") -> LineEval:
    """The line results of one estimate over the window span = (ka, kb) ticks."""
    spec = run.spec
    assert isinstance(spec, TestSpec) and run.targets is not None
    bands = Bands(spec.alarm_pct, spec.abort_pct, settings.offaxis_ref_radius_m)
    return evaluate(run.freqs_hz, run.targets, measured, uncertainty, bands,
                    (span[1] - span[0]) / fs, span[0], taper)


def run_verdict(run: Run, measured: np.ndarray, uncertainty: np.ndarray,
                settings: PlcSettings) -> tuple[str, str]:
    """The worst line status of one estimate and its text (`evaluate_run`'s, cheaply)."""
    spec = run.spec
    assert isinstance(spec, TestSpec) and run.targets is not None
    bands = Bands(spec.alarm_pct, spec.abort_pct, settings.offaxis_ref_radius_m)
    return verdict(run.freqs_hz, run.targets, measured, uncertainty, bands)


def results_msg(run: Run, ev: LineEval, k: int, iteration: int, final: bool,
                frf: Frf | None, fs: int, estimator: str = "") -> ResultsMsg:
    ident: dict[str, object] = {}
    if frf is not None:
        ident = {"method": frf.method, "emulated_s": float(frf.emulated_s),
                 "n_lines": len(frf.freqs_hz), "max_cond": float(np.max(frf.cond))}
    return ResultsMsg(run_uid=run.uid, test_name=run.name, k=k,
                      iteration=iteration, lines=ev.results, identification=ident,
                      emulated_s=(k - run.k_start) / fs, final=final,
                      status=worst_status([r.status for r in ev.results]),
                      estimator=estimator)


def peak_limits(spec: TestSpec | None, settings: PlcSettings) -> np.ndarray:
    """Instantaneous peak-acceleration aborts per axis, SI, (6,). spec None: identification.

    Default (spec sets none): factor * largest per-axis sum of line targets of the kind
    (a kind without targets uses the other kind's through offaxis_ref_radius_m) + floor,
    so noise and off-axis residuals never trip it but a runaway does."""
    if spec is None:
        t, r = settings.ident_peak_abort_mg * MG_M_S2, settings.ident_peak_abort_mrad_s2 * MRAD
        return np.array([t] * 3 + [r] * 3)
    sums = np.abs(spec.targets_si()).sum(axis=0)
    rad = settings.offaxis_ref_radius_m  # a kind without targets borrows the other's
    s_t = max(sums[:3].max(), sums[3:].max() * rad)
    s_r = max(sums[3:].max(), sums[:3].max() / rad)
    t = (spec.peak_abort_mg * MG_M_S2 if spec.peak_abort_mg is not None else
         settings.peak_abort_factor * s_t + settings.peak_abort_floor_mg * MG_M_S2)
    r = (spec.peak_abort_mrad_s2 * MRAD if spec.peak_abort_mrad_s2 is not None else
         settings.peak_abort_factor * s_r + settings.peak_abort_floor_mrad_s2 * MRAD)
    return np.array([t] * 3 + [r] * 3)
