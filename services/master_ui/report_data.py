"""A run file (proto.runfile) as report data: what a report or the UI's last-dwell view
needs (attributes, the accel6 stream around the dwell, the FRF, the final line results),
and, for verification, the simulated plant's true accel6 (`load_truth`)."""

from __future__ import annotations

import json
from collections.abc import Collection
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from microvib.master_ui.core import results as res
from microvib.master_ui.core.live import DwellView
from microvib.master_ui.core.spectra import amplitude_spectrum
from microvib.master_ui.core.validation import FrfTable
from microvib.master_ui.report import RunData
from microvib.proto import messages as m
from microvib.proto import runfile as rf


def _newer_fields(row: Any, have: Collection[str]) -> dict[str, Any]:
    """The results row's fields that only newer writers record (uncertainty, window_s)."""
    return {n: float(row[n]) for n in ("uncertainty", "window_s") if n in have}


def _results(f: h5py.File, run_uid: str, test: str) -> tuple[list[res.Row], int | None]:
    """Final line results as rows, and the tick k at which they were taken."""
    final = rf.final_results(f)
    if len(final) == 0:
        return [], None
    have = final.dtype.names or ()
    lines = [m.LineResult(axis=rf.text(r["axis"]), freq_hz=float(r["freq_hz"]),
                          target=float(r["target"]), actual=float(r["actual"]),
                          phase_rad=float(r["phase_rad"]), error_pct=float(r["error_pct"]),
                          offaxis_pct=float(r["offaxis_pct"]), status=rf.text(r["status"]),
                          # fields a results row has only from newer writers
                          **_newer_fields(r, have))
             for r in final]
    k = int(final["k"].max())
    msg = m.ResultsMsg(run_uid=run_uid, test_name=test, k=k,
                       iteration=int(final["iteration"].max()), lines=lines)
    return res.rows_from_results(msg), k


def _frf(f: h5py.File) -> tuple[FrfTable | None, np.ndarray | None, str]:
    if "frf/freqs_hz" not in f or f["frf/freqs_hz"].shape[0] == 0:
        return None, None, ""
    freqs, h, cond, info = rf.read_frf(f)
    order = np.argsort(freqs)
    return FrfTable(freqs_hz=freqs[order], h=h[order]), cond[order], info["method"]


def _accel(f: h5py.File, k_end: int | None, keep_s: float, fs_hz: float
           ) -> tuple[np.ndarray | None, float]:
    """accel6 rows up to k_end (the dwell's end), at most keep_s seconds of them, and the
    time of the first, s."""
    if "accel6/k" not in f:
        return None, 0.0
    k = f["accel6/k"][:]
    n = min(len(k), f["accel6/accel"].shape[0])
    k = k[:n]
    if n == 0:
        return None, 0.0
    end = n if k_end is None else int(np.searchsorted(k, k_end, side="left"))
    end = max(min(end, n), 1)
    start = max(0, end - int(keep_s * fs_hz))
    return f["accel6/accel"][start:end], float(k[start]) / fs_hz


def load_truth(path: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    """`runfile.read_truth` of a run file (RunFileError if it is not one)."""
    with rf.open_run(path) as f:
        return rf.read_truth(f)


def load_recording(path: str | Path) -> RunData:
    """A run file as report data (figures from the dwell before the final results)."""
    with rf.open_run(path) as f:
        a = f.attrs
        run_uid, test = rf.text(a["run_uid"]), rf.text(a.get("test_name", ""))
        fs = float(a.get("tick_rate_hz", m.TICK_RATE_HZ))
        spec_json = rf.text(a.get("spec_json", ""))
        spec = json.loads(spec_json) if spec_json else None
        sweep = rf.read_sweep(f)
        rows, k_res = _results(f, run_uid, test) if not sweep else ([], None)
        dwell = float((spec or {}).get("dwell_s", 2.0))
        k_end = rf.dwell_end_k(f)
        accel, t0 = _accel(f, k_end if k_end is not None else k_res, dwell, fs)
        frf, cond, method = _frf(f)
        status, reason = rf.run_status(f)
        versions = {"recorded by": rf.text(a.get("software_version", ""))}
        meta = json.loads(rf.text(a.get("metadata_json", "") or "{}") or "{}")
        coh = rf.read_coherence(f) if frf is not None else None
        if coh is not None:
            coh = coh[np.argsort(f["frf/freqs_hz"][:])] \
                if frf is not None and coh.shape == frf.h.shape else None
        return RunData(kind=str(meta.get("kind", "")), coherence=coh, sweep=sweep,
                       frf_fill=list(meta.get("frf_fill", []) or []),
                       test=test, run_uid=run_uid, spec=spec, rows=rows, exit_status=status,
                       reason=reason, frf=frf, frf_method=method, cond=cond, accel_si=accel,
                       fs_hz=fs, t0_s=t0, end_index=None,
                       rig={"rig": rf.text(a.get("rig", ""))},
                       rig_toml=rf.text(a.get("rig_toml", "")), versions=versions,
                       source=f"recording {Path(path).name}")


def load_dwell(path: str | Path, run_uid: str) -> DwellView | None:
    """The dwell of `run_uid`'s test and its flattop amplitude spectrum (None if absent)."""
    run = load_recording(path)
    if run.run_uid != run_uid or run.accel_si is None or run.accel_si.shape[0] < 16:
        return None
    f, amp = amplitude_spectrum(run.accel_si, run.fs_hz)
    return DwellView(run_uid, run.t0_s, run.fs_hz, run.accel_si, float(f[1]), amp)
