"""A sweep's measured profile in the run file: one dataset per pass, /sweep/pass_NNN
(proto/runfile.py has the rest of the layout).

    /sweep                 attrs: passes_hz ((P, 2) Hz: from, to of each pass),
                           limit_names, limit_units (JSON lists: the limit channels,
                           "leg_force" then the response channels, and their SI units)
    /sweep/pass_NNN        (n,) SWEEP_POINT-like rows, one per profile point in sweep
                           order, empty until the pass's complete profile came: freq_hz
                           (Hz, the window's mean drive frequency), reference (6,) (the
                           spec's reference amplitude), target (6,) (the notched one held),
                           actual (6,), uncertainty (6,) (SI: m/s^2 x3, rad/s^2 x3),
                           phase_rad (6,) (rad, relative to the drive's sine), status (6,),
                           notch (1: none), notched (the reference lowered by more than
                           NOTCHED_DB), leg_force_n (6,) (N, commanded peak per leg),
                           limit_value (L,) and limit (L,) (limit_units: the channel's
                           value and its limit there), window_k0 (tick), window_s (s);
                           attrs pass, from_hz, to_hz, units, columns

The DAQ creates the group and every pass's dataset when the run opens (a file in SWMR
mode cannot get new datasets later) and fills a pass when its complete profile comes
(ResultsMsg.sweep, not live). `read_sweep` reads it, and files recorded before it (no
/sweep: the profile from the /results rows of each pass's last message).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import h5py
import numpy as np

from microvib.proto.messages import AXES, ResultsMsg
from microvib.proto.runfile import RunFileError, fixed, read_events, text
from microvib.proto.sweepspec import NOTCHED_DB, SweepSpec, parse_any
from microvib.proto.testspec import SpecError

GROUP = "sweep"
MAX_PASSES = 200  # the spec's 100 sweeps up and down
UNITS = ("freq_hz: Hz; reference, target, actual, uncertainty: m/s^2 x3, rad/s^2 x3; "
         "phase_rad: rad; notch: 1; leg_force_n: N; limit_value, limit: limit_units; "
         "window_k0: tick; window_s: s")


@dataclass(frozen=True)
class SweepLayout:
    """What a sweep run's /sweep holds: its passes (from Hz, to Hz) and limit channels."""

    passes: list[tuple[float, float]]
    limit_names: list[str]
    limit_units: list[str]

    def dtype(self) -> np.dtype:
        v6, nl = ("<f8", (6,)), len(self.limit_names)
        fields: list[tuple[Any, ...]] = [
            ("freq_hz", "<f8"), ("reference", *v6), ("target", *v6), ("actual", *v6),
            ("uncertainty", *v6), ("phase_rad", *v6), ("status", "S12", (6,)),
            ("notch", "<f8"), ("notched", "?"), ("leg_force_n", *v6)]
        if nl:
            fields += [("limit_value", "<f8", (nl,)), ("limit", "<f8", (nl,))]
        return np.dtype([*fields, ("window_k0", "<i8"), ("window_s", "<f8")])


def layout(spec_json: str) -> SweepLayout | None:
    """The layout of a run whose spec (JSON) is a sweep's, None otherwise."""
    try:
        spec = parse_any(spec_json) if spec_json else None
    except (SpecError, ValueError):
        return None
    if not isinstance(spec, SweepSpec):
        return None
    n = spec.notching
    return SweepLayout(spec.passes()[:MAX_PASSES], n.limit_names() if n else [],
                       n.limit_units() if n else [])


def create(f: h5py.File, lay: SweepLayout) -> list[h5py.Dataset]:
    """The /sweep group and its empty pass datasets (before SWMR mode)."""
    g = f.create_group(GROUP)
    g.attrs.update({"passes_hz": np.asarray(lay.passes, float).reshape(-1, 2),
                    "limit_names": json.dumps(lay.limit_names),
                    "limit_units": json.dumps(lay.limit_units)})
    out = []
    for i, (f0, f1) in enumerate(lay.passes):
        ds = g.create_dataset(f"pass_{i:03d}", shape=(0,), maxshape=(None,),
                              dtype=lay.dtype(), chunks=(64,))
        ds.attrs.update({"pass": i, "from_hz": f0, "to_hz": f1, "units": UNITS,
                         "columns": "x,y,z,rx,ry,rz for (6,) fields; legs 1-6 for "
                         "leg_force_n"})
        out.append(ds)
    return out


def pass_rows(msg: ResultsMsg, dtype: np.dtype) -> np.ndarray:
    """A pass's complete profile message as /sweep rows (6 LineResults per point)."""
    assert msg.sweep is not None
    sw, extra = msg.sweep, msg.sweep.arrays()
    n = sw.n
    if len(msg.lines) != 6 * n:
        raise RunFileError(f"sweep pass {msg.iteration}: {len(msg.lines)} lines for {n} "
                           "points (6 per point)")
    rows = np.zeros(n, dtype)
    lines = msg.lines
    for key in ("target", "actual", "uncertainty", "phase_rad"):
        rows[key] = np.array([getattr(ln, key) for ln in lines], float).reshape(n, 6)
    rows["status"] = np.array([fixed(ln.status, 12) for ln in lines]).reshape(n, 6)
    rows["freq_hz"] = [lines[6 * i].freq_hz for i in range(n)]
    rows["window_k0"] = [lines[6 * i].window_k0 for i in range(n)]
    rows["window_s"] = [lines[6 * i].window_s for i in range(n)]
    rows["reference"], rows["notch"] = extra["reference"], extra["notch"]
    rows["notched"] = 20 * np.log10(np.maximum(extra["notch"], 1e-300)) < -NOTCHED_DB
    rows["leg_force_n"] = extra["leg_force_n"]
    if "limit" in (dtype.names or ()):
        rows["limit_value"], rows["limit"] = extra["limit_value"], extra["limit"]
    return rows


def _from_dataset(ds: h5py.Dataset, names: list[str], units: list[str]) -> dict[str, Any]:
    rows = ds[:]
    out: dict[str, Any] = {key: rows[key].astype(float) for key in (
        "freq_hz", "reference", "target", "actual", "uncertainty", "phase_rad", "notch",
        "leg_force_n", "window_s")}
    out["status"] = np.char.decode(rows["status"].astype("S"))
    out["notched"] = rows["notched"].astype(bool)
    out["window_k0"] = rows["window_k0"].astype(int)
    out["limits"] = {n: {"unit": u, "value": rows["limit_value"][:, j].astype(float),
                         "limit": rows["limit"][:, j].astype(float)}
                     for j, (n, u) in enumerate(zip(names, units, strict=True))}
    return out


def _from_results(rows: np.ndarray, p: int) -> dict[str, Any]:
    """Pass p's profile from /results (files recorded before /sweep)."""
    sel = rows[rows["iteration"] == p]
    sel = sel[sel["k"] == sel["k"].max()]  # the complete profile, not the live increments
    n = len(sel) // 6
    axes = [a.encode() for a in AXES]
    if n * 6 != len(sel) or not all(sel["axis"][i] == axes[i % 6] for i in range(len(sel))):
        raise RunFileError(f"/results of sweep pass {p}: rows are not 6 axes per point")
    grid = sel.reshape(n, 6)
    return {"freq_hz": grid["freq_hz"][:, 0].astype(float),
            **{key: grid[key].astype(float) for key in
               ("target", "actual", "uncertainty", "phase_rad")},
            "status": np.char.decode(grid["status"].astype("S")),
            "window_k0": grid["window_k0"][:, 0].astype(int),
            "window_s": grid["window_s"][:, 0].astype(float)}


def read_sweep(f: h5py.File) -> list[dict[str, Any]]:
    """A sweep run's measured profile, one dict per pass measured: "pass", "from_hz",
    "to_hz", "freq_hz" (n,), "target", "actual", "uncertainty" (n, 6) SI (axes x..rz;
    target: the notched reference), "phase_rad" (n, 6) rad (relative to the drive's
    sine), "status" (n, 6) str, "window_k0" (n,) tick, "window_s" (n,) s, "summary" (the
    pass's "sweep_pass" event figures, {} without one); from /sweep also "reference"
    (n, 6) SI, "notch" (n,), "notched" (n,) bool, "leg_force_n" (n, 6) N and "limits"
    {name: {"unit", "value" (n,), "limit" (n,)}}. [] for a run that is not a sweep."""
    if layout(text(f.attrs.get("spec_json", ""))) is None:
        return []
    summaries = {e["data"].get("pass"): e["data"] for e in read_events(f)
                 if e["kind"] == "sweep_pass" and e["source"] == "controller"} \
        if "events" in f else {}
    g = f.get(GROUP, None)
    names = json.loads(text(g.attrs["limit_names"])) if g is not None else []
    units = json.loads(text(g.attrs["limit_units"])) if g is not None else []
    filled = {int(ds.attrs["pass"]): ds for ds in (g.values() if g is not None else [])
              if isinstance(ds, h5py.Dataset) and ds.shape[0] > 0}
    rows: Any = f["results"][:] if "results" in f else np.zeros(0)
    old = {int(i) for i in np.unique(rows["iteration"])} if len(rows) and summaries else set()
    out = []
    for p in sorted(set(filled) | old):
        prof = _from_dataset(filled[p], names, units) if p in filled else \
            _from_results(rows, p)
        s = summaries.get(p, {})
        attrs = filled[p].attrs if p in filled else {}
        ends = [s.get(k, float(attrs[k]) if k in attrs else None) for k in ("from_hz",
                                                                             "to_hz")]
        out.append({"pass": p, "from_hz": ends[0], "to_hz": ends[1], **prof, "summary": s})
    return out
