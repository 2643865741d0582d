"""Reading run files: open (also files whose writer died), summaries, streams, FRF, results."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from microvib.daq.shell import layout as L
from microvib.proto import runref


class RunFileError(ValueError):
    """Not a readable microvib run file."""


def open_run(path: str | Path) -> h5py.File:
    """Open read-only. A file whose writer was killed is still flagged open-for-write; it
    opens in SWMR-read mode, as of its last flush."""
    try:
        return h5py.File(path, "r")
    except OSError as first:
        try:
            return h5py.File(path, "r", swmr=True)
        except OSError:
            raise RunFileError(f"{path}: cannot open as HDF5 ({first})") from None


def _text(v: Any) -> str:
    return v.decode("utf-8", errors="replace") if isinstance(v, bytes) else str(v)


@dataclass(frozen=True)
class RunSummary:
    """One run: ticks = accel6 rows recorded, gaps = holes in the accel6 ticks."""

    path: str
    run_uid: str
    test: str
    start: str
    status: str
    reason: str
    ticks: int
    gaps: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def summarize(path: str | Path) -> RunSummary:
    """One line about a run. status "running" in a file nobody writes means the writer died:
    it is reported as "incomplete"."""
    with open_run(path) as f:
        if f.attrs.get("format") != L.FORMAT:
            raise RunFileError(f"{path}: not a {L.FORMAT} file")
        st = f["run/status"][0]
        status = _text(st["status"])
        if status == "running" and "status" not in f.attrs:
            status = "incomplete"
        return RunSummary(path=str(path), run_uid=_text(f.attrs["run_uid"]),
                          test=_text(f.attrs["test_name"]),
                          start=_text(f.attrs["start_wall_time"]), status=status,
                          reason=_text(st["reason"]), ticks=int(f["accel6/k"].shape[0]),
                          gaps=int(np.sum(f["gaps"][:]["stream"] == b"accel6")))


def list_runs(directory: str | Path) -> list[RunSummary]:
    """Every readable run file in `directory` (not recursive), oldest first."""
    out = []
    for p in sorted(Path(directory).glob("*.h5")):
        try:
            out.append(summarize(p))
        except (RunFileError, KeyError, OSError):
            continue
    return sorted(out, key=lambda r: (r.start, r.path))


def find_run(ref: str, directory: str | Path) -> Path:
    """A run by path, file name, or (prefix of) run uid inside `directory`."""
    p = Path(ref)
    if p.is_file():
        return p
    if (Path(directory) / ref).is_file():
        return Path(directory) / ref
    cands = [runref.Candidate(r.run_uid, r.test, r.start, r.path) for r in list_runs(directory)]
    try:
        return runref.pick(ref, cands, directory)
    except runref.RunRefError as exc:
        raise RunFileError(str(exc)) from None


def read_stream(f: h5py.File, stream: str) -> tuple[np.ndarray, np.ndarray]:
    """(k (n,), data (n, w)) of a sample stream ("sensors", "accel6", "drive", "applied",
    "verification"), cut to the rows whose tick index was written."""
    g = f[stream]
    data_name = {"sensors": "volts", "accel6": "accel",
                 L.TRUTH_GROUP: L.TRUTH_NAME}.get(stream, "force_n")
    k = g["k"][:]
    data = g[data_name][: len(k)]
    n = min(len(k), len(data))
    valid = np.flatnonzero(k[:n] < 0)
    if len(valid):
        n = int(valid[0])
    return k[:n], data[:n]


def read_truth(f: h5py.File) -> tuple[np.ndarray, np.ndarray] | None:
    """(k (n,), accel6_true (n, 6) m/s^2 x3, rad/s^2 x3): the simulated plant's true
    acceleration at O, on the same ticks as /sensors (NaN rows where a block had none);
    None when the file has none (a hardware plant) or no row carries it."""
    if f"{L.TRUTH_GROUP}/{L.TRUTH_NAME}" not in f:
        return None
    k, truth = read_stream(f, L.TRUTH_GROUP)
    if not np.isfinite(truth).any():
        return None
    return k, truth


def read_frf(f: h5py.File) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """(freqs_hz (n,), H complex (n, 6, 6), cond (n,), info) of the last identified FRF."""
    g = f["frf"]
    freqs = g["freqs_hz"][:]
    h = g["h_re"][:] + 1j * g["h_im"][:]
    info = g["info"][0]
    return freqs, h, g["cond"][:], {"run_uid": _text(info["run_uid"]),
                                     "method": _text(info["method"]),
                                     "emulated_s": float(info["emulated_s"]),
                                     "count": int(info["count"])}


def read_results(f: h5py.File) -> list[dict[str, Any]]:
    rows = f["results"][:]
    return [{name: (_text(r[name]) if rows.dtype[name].kind == "S" else r[name].item())
             for name in rows.dtype.names} for r in rows]


def read_events(f: h5py.File) -> list[dict[str, Any]]:
    out = []
    for r in f["events"][:]:
        out.append({"k": int(r["k"]), "source": _text(r["source"]), "kind": _text(r["kind"]),
                    "severity": _text(r["severity"]), "message": _text(r["message"]),
                    "data": json.loads(_text(r["data_json"]) or "{}")})
    return out


def check_ticks(f: h5py.File, stream: str) -> dict[str, int]:
    """Tick accounting of a stream: rows, first/last tick, gap ticks recorded, and whether
    every tick from first to last is present exactly once or listed as a gap (ok = 1)."""
    k, _ = read_stream(f, stream)
    gaps = [g for g in f["gaps"][:] if _text(g["stream"]) == stream]
    gap_ticks = sum(int(g["k_end"] - g["k_start"]) for g in gaps)
    if len(k) == 0:
        return {"rows": 0, "first": -1, "last": -1, "gap_ticks": gap_ticks, "ok": 1}
    strictly_increasing = bool(np.all(np.diff(k) > 0))
    span = int(k[-1] - k[0] + 1)
    covered = len(k) + sum(int(g["k_end"] - g["k_start"]) for g in gaps
                           if g["k_end"] <= k[-1] + 1)
    ok = int(strictly_increasing and covered == span)
    return {"rows": len(k), "first": int(k[0]), "last": int(k[-1]), "gap_ticks": gap_ticks,
            "ok": ok}
