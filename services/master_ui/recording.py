"""Read a DAQ run file (HDF5, layout `microvib-run` v1) into report data.

The UI never imports the DAQ: it reads the file format, which documents itself (attribute
and dataset names, units as attributes). Only what a report needs is read: attributes, the
accel6 stream around the dwell, the FRF, the final line results; and, for verification,
the simulated plant's true accel6 (`read_truth`, `load_truth`).
"""

from __future__ import annotations

import json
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
from microvib.proto import runref

FORMAT = "microvib-run"
SUFFIXES = (".h5", ".hdf5")


class RecordingError(ValueError):
    """Not a readable run file."""


def _text(v: Any) -> str:
    return v.decode("utf-8", errors="replace") if isinstance(v, bytes) else str(v)


def open_recording(path: str | Path) -> h5py.File:
    """Open read-only without a file lock (so a reader never keeps the DAQ from reopening
    a file to stamp its final status); a file still or last written in SWMR mode opens in
    SWMR-read mode."""
    try:
        return h5py.File(path, "r", locking=False)
    except OSError as first:
        try:
            return h5py.File(path, "r", swmr=True, locking=False)
        except OSError:
            raise RecordingError(f"{path}: cannot open as HDF5 ({first})") from None


def summary(path: str | Path) -> dict[str, Any]:
    """run_uid, test, start, status, reason of a run file (RecordingError if not one)."""
    with open_recording(path) as f:
        a = f.attrs
        if _text(a.get("format", "")) != FORMAT:
            raise RecordingError(f"{path}: not a {FORMAT} file")
        status = _text(a["status"]) if "status" in a else _status_row(f)[0]
        try:
            kind = str(json.loads(_text(a.get("metadata_json", "{}"))).get("kind", ""))
        except ValueError:
            kind = ""
        return {"path": str(path), "name": Path(path).name, "run_uid": _text(a["run_uid"]),
                "test": _text(a.get("test_name", "")),
                "start": _text(a.get("start_wall_time", "")), "status": status,
                "reason": _text(a["reason"]) if "reason" in a else _status_row(f)[1],
                "size_bytes": Path(path).stat().st_size, "kind": kind}


def _status_row(f: h5py.File) -> tuple[str, str]:
    if "run/status" not in f:
        return "incomplete", ""
    row = f["run/status"][0]
    status = _text(row["status"])
    return ("incomplete" if status == "running" else status), _text(row["reason"])


def list_recordings(directory: str | Path) -> list[dict[str, Any]]:
    """Summaries of every readable run file in `directory`, newest first."""
    out = []
    d = Path(directory)
    if not d.is_dir():
        return out
    for p in d.iterdir():
        if p.suffix in SUFFIXES and p.is_file():
            try:
                out.append(summary(p))
            except (RecordingError, KeyError, OSError):
                continue
    return sorted(out, key=lambda s: (s["start"], s["name"]), reverse=True)


def find_recording(ref: str, directory: str | Path) -> Path:
    """A run file by path, file name, or (unique prefix of) run uid in `directory`."""
    p = Path(ref)
    if p.is_file():
        return p
    if (Path(directory) / ref).is_file():
        return Path(directory) / ref
    cands = [runref.Candidate(s["run_uid"], s["test"], s["start"], s["path"])
             for s in list_recordings(directory)]
    try:
        return runref.pick(ref, cands, directory)
    except runref.RunRefError as exc:
        raise RecordingError(str(exc)) from None


def _optional(row: np.void, names: tuple[str, ...]) -> dict[str, float]:
    """Fields a results row has only from newer writers (files before them lack them)."""
    have = row.dtype.names or ()
    return {n: float(row[n]) for n in names if n in have}


def _results(f: h5py.File, run_uid: str, test: str) -> tuple[list[res.Row], int | None]:
    """Final line results as rows, and the tick k at which they were taken."""
    if "results" not in f or f["results"].shape[0] == 0:
        return [], None
    rows = f["results"][:]
    final = rows[rows["final"]] if rows["final"].any() else rows[
        rows["iteration"] == rows["iteration"].max()]
    lines = [m.LineResult(axis=_text(r["axis"]), freq_hz=float(r["freq_hz"]),
                          target=float(r["target"]), actual=float(r["actual"]),
                          phase_rad=float(r["phase_rad"]), error_pct=float(r["error_pct"]),
                          offaxis_pct=float(r["offaxis_pct"]), status=_text(r["status"]),
                          **_optional(r, ("uncertainty", "window_s")))
             for r in final]
    k = int(final["k"].max())
    msg = m.ResultsMsg(schema=m.SCHEMA_VERSION, run_uid=run_uid, test_name=test, k=k,
                       iteration=int(final["iteration"].max()), lines=lines)
    return res.rows_from_results(msg), k


def _frf(f: h5py.File) -> tuple[FrfTable | None, np.ndarray | None, str]:
    if "frf/freqs_hz" not in f or f["frf/freqs_hz"].shape[0] == 0:
        return None, None, ""
    g = f["frf"]
    freqs = g["freqs_hz"][:]
    order = np.argsort(freqs)
    h = (g["h_re"][:] + 1j * g["h_im"][:])[order]
    cond = g["cond"][:][order] if "cond" in g else None
    method = _text(g["info"][0]["method"]) if "info" in g and g["info"].shape[0] else ""
    return FrfTable(freqs_hz=freqs[order], h=h), cond, method


def dwell_end_k(f: h5py.File) -> int | None:
    """The tick the steady state ended: the controller's last RUNNING -> RAMP_DOWN (or
    -> ABORTED) transition among the recorded events; None if there is none."""
    if "events" not in f:
        return None
    end = None
    for ev in f["events"][:]:
        if _text(ev["kind"]) != "sequencer_state":
            continue
        try:
            data = json.loads(_text(ev["data_json"]) or "{}")
        except ValueError:
            continue
        if data.get("from") == "RUNNING" and data.get("to") in ("RAMP_DOWN", "ABORTED"):
            end = int(ev["k"])
    return end


def _accel(f: h5py.File, k_end: int | None, keep_s: float, fs_hz: float
           ) -> tuple[np.ndarray | None, float, int | None]:
    """accel6 rows up to k_end (the dwell's end), at most keep_s seconds of them."""
    if "accel6/k" not in f:
        return None, 0.0, None
    k = f["accel6/k"][:]
    n = min(len(k), f["accel6/accel"].shape[0])
    k = k[:n]
    if n == 0:
        return None, 0.0, None
    end = n if k_end is None else int(np.searchsorted(k, k_end, side="left"))
    end = max(min(end, n), 1)
    start = max(0, end - int(keep_s * fs_hz))
    data = f["accel6/accel"][start:end]
    return data, float(k[start]) / fs_hz, None


TRUTH = "verification/accel6_true"  # (n, 6) SI; its tick index is verification/k


def read_truth(f: h5py.File) -> tuple[np.ndarray, np.ndarray] | None:
    """(k (n,) ticks, accel6_true (n, 6) m/s^2 x3, rad/s^2 x3): the true noise-free
    acceleration at O a simulated plant sent beside its channels (NaN rows where a block
    had none); None when the run has none (a hardware plant) or no row carries it."""
    if TRUTH not in f or "verification/k" not in f:
        return None
    k = f["verification/k"][:]
    n = min(len(k), f[TRUTH].shape[0])
    unwritten = np.flatnonzero(k[:n] < 0)  # SWMR: rows whose tick was not flushed
    n = int(unwritten[0]) if len(unwritten) else n
    truth = f[TRUTH][:n]
    if not np.isfinite(truth).any():
        return None
    return k[:n], truth


def load_truth(path: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    """`read_truth` of a run file (RecordingError if it is not one)."""
    with open_recording(path) as f:
        if _text(f.attrs.get("format", "")) != FORMAT:
            raise RecordingError(f"{path}: not a {FORMAT} file")
        return read_truth(f)


def load_recording(path: str | Path) -> RunData:
    """A run file as report data (figures from the dwell before the final results)."""
    with open_recording(path) as f:
        a = f.attrs
        if _text(a.get("format", "")) != FORMAT:
            raise RecordingError(f"{path}: not a {FORMAT} file")
        run_uid, test = _text(a["run_uid"]), _text(a.get("test_name", ""))
        fs = float(a.get("tick_rate_hz", m.TICK_RATE_HZ))
        spec = json.loads(_text(a["spec_json"])) if _text(a.get("spec_json", "")) else None
        rows, k_res = _results(f, run_uid, test)
        dwell = float((spec or {}).get("dwell_s", 2.0))
        k_end = dwell_end_k(f)
        accel, t0, end_index = _accel(f, k_end if k_end is not None else k_res, dwell, fs)
        frf, cond, method = _frf(f)
        status, reason = (_text(a["status"]), _text(a.get("reason", ""))) \
            if "status" in a else _status_row(f)
        versions = {"recorded by": _text(a.get("software_version", ""))}
        meta = json.loads(_text(a.get("metadata_json", "") or "{}") or "{}")
        coh = f["frf/coherence"][:] if "frf/coherence" in f else None
        if coh is not None and (frf is None or coh.shape != frf.h.shape):
            coh = None
        elif coh is not None:
            coh = coh[np.argsort(f["frf/freqs_hz"][:])]
        return RunData(kind=str(meta.get("kind", "")), coherence=coh,
                       frf_fill=list(meta.get("frf_fill", []) or []),
                       test=test, run_uid=run_uid, spec=spec, rows=rows, exit_status=status,
                       reason=reason, frf=frf, frf_method=method, cond=cond, accel_si=accel,
                       fs_hz=fs, t0_s=t0, end_index=end_index,
                       rig={"rig": _text(a.get("rig", ""))},
                       rig_toml=_text(a.get("rig_toml", "")), versions=versions,
                       source=f"recording {Path(path).name}")


def load_dwell(path: str | Path, run_uid: str) -> DwellView | None:
    """The dwell of `run_uid`'s test and its flattop amplitude spectrum (None if absent)."""
    run = load_recording(path)
    if run.run_uid != run_uid or run.accel_si is None or run.accel_si.shape[0] < 16:
        return None
    f, amp = amplitude_spectrum(run.accel_si, run.fs_hz)
    return DwellView(run_uid, run.t0_s, run.fs_hz, run.accel_si, float(f[1]), amp)
