"""The run file: one HDF5 file per run, written by the DAQ, read by everyone else.

The format is part of the contract, like the messages: its layout (below, and in
proto/README.md, "Run files"), the table dtypes the writer uses, and the one reader.

    /                      attrs: format ("microvib-run"), format_version, run_uid, test_name,
                           rig (Zenoh rig key), start_k (tick), start_wall_time (ISO 8601),
                           tick_rate_hz, software_version, spec_json, rig_toml, plant_kind,
                           plant_software_version, metadata_json, seeds_json, lines_hz
                           (Hz); at a clean close also status, reason, stop_k,
                           stop_wall_time
    /run/status            (1,) STATUS: "running" until closed, then the exit status
    /channels/*            the channel table: name, position_m (m), direction (1),
                           sensitivity_v_per_m_s2 (V/(m/s^2)), range_v (V), bits,
                           noise_density_m_s2_rthz ((m/s^2)/sqrt(Hz)), sensitivity_tol_rel
                           (1), alignment_tol_rad (rad)
    /reduction/matrix_v    (6, C) (m/s^2 or rad/s^2)/V, the reduction in use at start;
                           attrs cond, rows
    /sensors/volts         (n, C) V;  /sensors/k (n,) tick of each row
    /sensors/blocks        (nb,) SENSOR_BLOCK: one row per block received
    /applied/force_n, k, blocks  (n, 6) N: forces the actuators produced (only when the
                           plant reported them when the run started; NaN rows where absent)
    /accel6/accel          (n, 6) m/s^2 x3, rad/s^2 x3;  /accel6/k;  /accel6/blocks;
    /accel6/excluded       (nb,) field `excluded` (C,) bool: channels excluded per block
    /drive/force_n         (n, 6) N;  /drive/k;  /drive/blocks
    /verification/accel6_true, k, blocks  (n, 6) m/s^2 x3, rad/s^2 x3: the true noise-free
                           acceleration at O from a simulated plant (SensorBlock.accel6_true),
                           rows and k exactly as /sensors (NaN rows where a block had none);
                           absent for hardware (a clean close removes it when no block
                           carried truth)
    /gaps                  (ng,) GAP: missing ticks [k_start, k_end) per stream
    /events                (ne,) EVENT from every service (data_json: the event's data)
    /frf/freqs_hz (Hz), h_re, h_im ((m/s^2 or rad/s^2)/N), cond, coherence (1), info
                           the last identified FRF; attrs convention
    /results               (nr,) RESULT: line results (every iteration, `final` marks the
                           last): per axis and line target, actual, error, off-axis, the
                           controller's status, its standard uncertainty and the fit's
                           window (window_k0, window_s, window_taper)
    /sweep/pass_NNN        a sweep's measured profile, one dataset per pass
                           (proto/sweepfile.py)

Every dataset carries `units`; sample datasets carry `columns`, tick indices
`tick_rate_hz`. Every tick appears at most once per stream (`k` strictly increasing);
missing ticks are rows of /gaps. The file is written in SWMR mode, so after a crash it
opens (`open_run` falls back to SWMR-read) and holds everything up to the last flush;
rows whose tick index was not flushed read as k = -1 and are cut by `read_stream`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from microvib.proto.states import Seq

FORMAT = "microvib-run"
FORMAT_VERSION = 1
SUFFIXES = (".h5", ".hdf5")
ACCEL_COLUMNS = "x,y,z,rx,ry,rz"
ACCEL_UNITS = "m/s^2,m/s^2,m/s^2,rad/s^2,rad/s^2,rad/s^2"
LEG_COLUMNS = "leg1,leg2,leg3,leg4,leg5,leg6"
TRUTH_GROUP = "verification"
TRUTH_NAME = "accel6_true"
TRUTH_DESCRIPTION = ("true noise-free acceleration at O from a simulated plant; absent for "
                     "hardware")
STREAMS = ("sensors", "accel6", "drive")
_DATA_OF = {"sensors": "volts", "accel6": "accel", TRUTH_GROUP: TRUTH_NAME,
            "drive": "force_n", "applied": "force_n"}

STATUS = np.dtype([("status", "S16"), ("reason", "S256"), ("stop_k", "<i8"),
                   ("stop_wall_time", "S32")])
SENSOR_BLOCK = np.dtype([("seq", "<i8"), ("k0", "<i8"), ("n_ticks", "<i4"), ("row", "<i8"),
                         ("n_rows", "<i4"), ("saturated_legs", "u1"), ("endstop_legs", "u1"),
                         ("watchdog_tripped", "?"), ("free_running", "?"),
                         ("drive_epoch", "<i8")])
ACCEL_BLOCK = np.dtype([("seq", "<i8"), ("source_seq", "<i8"), ("k0", "<i8"),
                        ("n_ticks", "<i4"), ("row", "<i8"), ("n_rows", "<i4"), ("valid", "?"),
                        ("cond", "<f8")])
DRIVE_BLOCK = np.dtype([("seq", "<i8"), ("epoch", "<i8"), ("k0", "<i8"), ("n_ticks", "<i4"),
                        ("row", "<i8"), ("n_rows", "<i4"), ("realtime", "?")])
GAP = np.dtype([("stream", "S16"), ("k_start", "<i8"), ("k_end", "<i8")])
EVENT = np.dtype([("k", "<i8"), ("source", "S32"), ("kind", "S64"), ("severity", "S8"),
                  ("message", "S512"), ("data_json", "S2048")])
RESULT = np.dtype([("iteration", "<i4"), ("final", "?"), ("k", "<i8"), ("axis", "S4"),
                   ("freq_hz", "<f8"), ("target", "<f8"), ("actual", "<f8"),
                   ("phase_rad", "<f8"), ("error_pct", "<f8"), ("offaxis_pct", "<f8"),
                   ("status", "S12"), ("uncertainty", "<f8"), ("window_s", "<f8"),
                   ("window_k0", "<i8"), ("window_taper", "S8")])
FRF_INFO = np.dtype([("run_uid", "S64"), ("method", "S32"), ("emulated_s", "<f8"),
                     ("count", "<i8")])


def fixed(text: str, size: int) -> bytes:
    """UTF-8 bytes cut to fit a fixed-length field of `size` bytes (never mid-character)."""
    raw = text.encode("utf-8")
    if len(raw) <= size:
        return raw
    return raw[:size].decode("utf-8", errors="ignore").encode("utf-8")


def text(v: Any) -> str:
    """An attribute or fixed-length field as str."""
    return v.decode("utf-8", errors="replace") if isinstance(v, bytes) else str(v)


# --- opening and finding ---------------------------------------------------------------


class RunFileError(ValueError):
    """Not a readable microvib run file (or no such run)."""


def open_run(path: str | Path) -> h5py.File:
    """Open read-only, without a file lock (a reader never keeps the DAQ from reopening a
    file to stamp its final status). A file still, or last, written in SWMR mode (its
    writer alive, or killed) opens in SWMR-read mode, as of its last flush. Raises
    RunFileError for anything that is not a run file."""
    try:
        f = h5py.File(path, "r", locking=False)
    except OSError as first:
        try:
            f = h5py.File(path, "r", swmr=True, locking=False)
        except OSError:
            raise RunFileError(f"{path}: cannot open as HDF5 ({first})") from None
    if text(f.attrs.get("format", "")) != FORMAT:
        f.close()
        raise RunFileError(f"{path}: not a {FORMAT} file")
    return f


@dataclass(frozen=True)
class RunSummary:
    """One run file: ticks = accel6 rows recorded, gaps = holes in the accel6 ticks;
    kind = the run's kind from its metadata ("identification", "test", ...)."""

    path: str
    name: str
    run_uid: str
    test: str
    kind: str
    start: str
    status: str
    reason: str
    ticks: int
    gaps: int
    size_bytes: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_status(f: h5py.File) -> tuple[str, str]:
    """(exit status, reason). A file nobody closed ("running" without the close
    attributes: its writer died, or still writes) reads as "incomplete"."""
    if "status" in f.attrs:
        return text(f.attrs["status"]), text(f.attrs.get("reason", ""))
    if "run/status" not in f:
        return "incomplete", ""
    row = f["run/status"][0]
    status = text(row["status"])
    return ("incomplete" if status == "running" else status), text(row["reason"])


def summarize(path: str | Path) -> RunSummary:
    """One line about a run file (RunFileError if it is not one)."""
    with open_run(path) as f:
        a = f.attrs
        try:
            kind = str(json.loads(text(a.get("metadata_json", "{}"))).get("kind", ""))
        except ValueError:
            kind = ""
        status, reason = run_status(f)
        ticks = int(f["accel6/k"].shape[0]) if "accel6/k" in f else 0
        gaps = int(np.sum(f["gaps"][:]["stream"] == b"accel6")) if "gaps" in f else 0
        return RunSummary(path=str(path), name=Path(path).name, run_uid=text(a["run_uid"]),
                          test=text(a.get("test_name", "")), kind=kind,
                          start=text(a.get("start_wall_time", "")), status=status,
                          reason=reason, ticks=ticks, gaps=gaps,
                          size_bytes=Path(path).stat().st_size)


def list_runs(directory: str | Path) -> list[RunSummary]:
    """Every readable run file in `directory` (not recursive), oldest first."""
    d = Path(directory)
    if not d.is_dir():
        return []
    out = []
    for p in d.iterdir():
        if p.suffix in SUFFIXES and p.is_file():
            try:
                out.append(summarize(p))
            except (RunFileError, KeyError, OSError):
                continue
    return sorted(out, key=lambda r: (r.start, r.name))


def find_run(ref: str, directory: str | Path) -> Path:
    """A run file by path, file name, run uid or a unique prefix of one, in `directory`.
    RunFileError when there is none, or several (listed)."""
    p = Path(ref)
    if p.is_file():
        return p
    if (Path(directory) / ref).is_file():
        return Path(directory) / ref
    runs = list_runs(directory)
    exact = [r for r in runs if r.run_uid == ref]
    hits = exact or [r for r in runs if r.run_uid.startswith(ref)]
    if len(hits) == 1:
        return Path(hits[0].path)
    if not hits:
        raise RunFileError(f"{ref}: no run with that path or run uid in {directory}")
    listed = "; ".join(f"{r.run_uid} ({r.name})" for r in hits[:10])
    more = f" and {len(hits) - 10} more" if len(hits) > 10 else ""
    raise RunFileError(f"{ref}: {len(hits)} runs match in {directory}: {listed}{more}")


# --- reading ------------------------------------------------------------------------------


def read_stream(f: h5py.File, stream: str) -> tuple[np.ndarray, np.ndarray]:
    """(k (n,), data (n, w)) of a sample stream ("sensors", "accel6", "drive", "applied",
    "verification"), cut to the rows whose tick index was written."""
    g = f[stream]
    k = g["k"][:]
    data = g[_DATA_OF[stream]][: len(k)]
    n = min(len(k), len(data))
    unwritten = np.flatnonzero(k[:n] < 0)
    if len(unwritten):
        n = int(unwritten[0])
    return k[:n], data[:n]


def read_truth(f: h5py.File) -> tuple[np.ndarray, np.ndarray] | None:
    """(k (n,), accel6_true (n, 6) m/s^2 x3, rad/s^2 x3): the simulated plant's true
    acceleration at O, on the same ticks as /sensors (NaN rows where a block had none);
    None when the file has none (a hardware plant) or no row carries it."""
    if f"{TRUTH_GROUP}/{TRUTH_NAME}" not in f or f"{TRUTH_GROUP}/k" not in f:
        return None
    k, truth = read_stream(f, TRUTH_GROUP)
    if not np.isfinite(truth).any():
        return None
    return k, truth


def read_frf(f: h5py.File) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """(freqs_hz (n,), H complex (n, 6, 6), cond (n,), info) of the last identified FRF,
    in the order recorded (n = 0 when none was)."""
    g = f["frf"]
    freqs = g["freqs_hz"][:]
    h = g["h_re"][:] + 1j * g["h_im"][:]
    info = g["info"][0]
    return freqs, h, g["cond"][:], {"run_uid": text(info["run_uid"]),
                                     "method": text(info["method"]),
                                     "emulated_s": float(info["emulated_s"]),
                                     "count": int(info["count"])}


def read_coherence(f: h5py.File) -> np.ndarray | None:
    """(n, 6, 6) coherence of the last FRF, or None when not estimated."""
    if "frf/coherence" not in f or f["frf/coherence"].shape[0] == 0:
        return None
    coh = f["frf/coherence"][:]
    return None if not np.isfinite(coh).any() else coh


def read_results(f: h5py.File) -> list[dict[str, Any]]:
    """Every /results row as a dict (text fields as str), in the order written."""
    rows = f["results"][:]
    return [{name: (text(r[name]) if rows.dtype[name].kind == "S" else r[name].item())
             for name in rows.dtype.names} for r in rows]


def final_results(f: h5py.File) -> np.ndarray:
    """The /results rows of the last iteration (`final`, else the highest iteration)."""
    if "results" not in f or f["results"].shape[0] == 0:
        return np.zeros(0, RESULT)
    rows = f["results"][:]
    if rows["final"].any():
        result: np.ndarray = rows[rows["final"]]
        return result
    last: np.ndarray = rows[rows["iteration"] == rows["iteration"].max()]
    return last


def read_events(f: h5py.File) -> list[dict[str, Any]]:
    out = []
    for r in f["events"][:]:
        try:
            data = json.loads(text(r["data_json"]) or "{}")
        except ValueError:
            data = {}
        out.append({"k": int(r["k"]), "source": text(r["source"]), "kind": text(r["kind"]),
                    "severity": text(r["severity"]), "message": text(r["message"]),
                    "data": data})
    return out


def dwell_end_k(f: h5py.File) -> int | None:
    """The tick the steady state ended: the controller's last RUNNING -> RAMP_DOWN (or
    -> ABORTED) transition among the recorded events; None if there is none."""
    if "events" not in f:
        return None
    end = None
    for ev in read_events(f):
        data = ev["data"]
        if ev["kind"] == "sequencer_state" and data.get("from") == Seq.RUNNING \
                and data.get("to") in (Seq.RAMP_DOWN, Seq.ABORTED):
            end = ev["k"]
    return end


def check_ticks(f: h5py.File, stream: str) -> dict[str, int]:
    """Tick accounting of a stream: rows, first/last tick, gap ticks recorded, and whether
    every tick from first to last is present exactly once or listed as a gap (ok = 1)."""
    k, _ = read_stream(f, stream)
    gaps = [g for g in f["gaps"][:] if text(g["stream"]) == stream]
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


def read_sweep(f: h5py.File) -> list[dict[str, Any]]:
    """A sweep run's measured profile, one dict per pass (proto.sweepfile.read_sweep: the
    /sweep datasets, or /results in files recorded before them); [] for other runs."""
    from microvib.proto.sweepfile import read_sweep as read  # it imports this module

    return read(f)
