"""Run bookkeeping for the PLC: uids, run documents, results messages, limits of a run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from microvib.controller.core.drive import LineEval, evaluate
from microvib.controller.core.frf import Frf
from microvib.controller.core.settings import PlcSettings
from microvib.proto.messages import SCHEMA_VERSION, ResultsMsg, RunDoc
from microvib.proto.testspec import MG_M_S2, MRAD, TestSpec


@dataclass
class Run:
    """One identification or test run: its documents share `uid`."""

    uid: str
    kind: str  # "identification" | "test"
    name: str
    k_start: int
    freqs_hz: np.ndarray
    spec: TestSpec | None = None
    targets: np.ndarray | None = None
    alarmed: set[str] = field(default_factory=set)
    iterations: int = 0


def run_uid(name: str, counter: int, k: int) -> str:
    """Deterministic: the same test, counter and tick give the same uid."""
    return f"{name}-{counter:04d}-k{k}"


def start_doc(run: Run, metadata: dict[str, object]) -> RunDoc:
    spec_json = run.spec.model_dump_json() if run.spec is not None else ""
    meta = {"kind": run.kind, "lines_hz": [float(f) for f in run.freqs_hz], **metadata}
    return RunDoc(schema=SCHEMA_VERSION, kind="start", run_uid=run.uid, k=run.k_start,
                  test_name=run.name, spec_json=spec_json, metadata=meta)


def stop_doc(run: Run, k: int, exit_status: str, reason: str, fs: int) -> RunDoc:
    return RunDoc(schema=SCHEMA_VERSION, kind="stop", run_uid=run.uid, k=k,
                  test_name=run.name, exit_status=exit_status, reason=reason,
                  metadata={"kind": run.kind, "emulated_s": (k - run.k_start) / fs})


def evaluate_run(run: Run, measured: np.ndarray, settings: PlcSettings) -> LineEval:
    spec = run.spec
    assert spec is not None and run.targets is not None
    return evaluate(run.freqs_hz, run.targets, measured, spec.alarm_pct, spec.abort_pct,
                    settings.offaxis_ref_radius_m)


def results_msg(run: Run, ev: LineEval, k: int, iteration: int, final: bool,
                frf: Frf | None, fs: int) -> ResultsMsg:
    ident: dict[str, object] = {}
    if frf is not None:
        ident = {"method": frf.method, "emulated_s": float(frf.emulated_s),
                 "n_lines": len(frf.freqs_hz), "max_cond": float(np.max(frf.cond))}
    return ResultsMsg(schema=SCHEMA_VERSION, run_uid=run.uid, test_name=run.name, k=k,
                      iteration=iteration, lines=ev.results, identification=ident,
                      emulated_s=(k - run.k_start) / fs, final=final)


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
