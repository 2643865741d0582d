"""Exports of a run: the identified FRF as UFF dataset 58 (pyuff), line results as CSV.

UFF58 mapping: one dataset per (DOF i, leg j), function type 4 (frequency response
function), response node 1 (the point O) with direction i + 1 (1-3: X, Y, Z translation,
4-6: rotation about X, Y, Z), reference node 100 + leg (101-106) with direction 1 (the leg
axis), abscissa frequency in Hz (uneven spacing: the x values are stored), ordinate
acceleration (m/s^2 or rad/s^2) per excitation force (N). Binary by default, so the read
back values are bit-identical; ASCII keeps about 11 significant digits.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pyuff

from microvib.proto.messages import AXES
from microvib.proto.runfile import open_run, read_frf, read_results

MG_M_S2 = 9.80665e-3
RESPONSE_NODE = 1
LEG_NODE0 = 100


class ExportError(ValueError):
    """Nothing (or nothing usable) to export."""


def frf_datasets(freqs_hz: np.ndarray, h: np.ndarray, run_uid: str, method: str,
                 binary: bool = True) -> list[dict]:
    """The 36 pyuff dataset-58 dicts for H (n, 6, 6)."""
    if len(freqs_hz) < 2:
        raise ExportError(f"UFF58 needs at least 2 frequencies (the FRF has {len(freqs_hz)})")
    out = []
    for i in range(6):
        unit = "m/s^2/N" if i < 3 else "rad/s^2/N"
        for j in range(6):
            out.append(pyuff.prepare_58(
                binary=int(binary), func_type=4, rsp_node=RESPONSE_NODE, rsp_dir=i + 1,
                ref_node=LEG_NODE0 + j + 1, ref_dir=1, rsp_ent_name="O",
                ref_ent_name=f"leg{j + 1}", id1=f"microvib FRF {AXES[i]}/leg{j + 1}",
                id2=f"run {run_uid}"[:80], id3=f"method {method}"[:80],
                id4="H[i,j] = DOF i at O per N on leg j", id5="SI units",
                abscissa_spacing=0, abscissa_spec_data_type=18,
                ordinate_spec_data_type=12, orddenom_spec_data_type=13,
                abscissa_axis_units_lab="Hz", ordinate_axis_units_lab=unit,
                data=np.ascontiguousarray(h[:, i, j]).astype(complex),
                x=np.asarray(freqs_hz, dtype=np.float64)))
    return out


def export_uff58(run_path: str | Path, out_path: str | Path, binary: bool = True) -> int:
    """Write the run's identified FRF to out_path (replaced); returns the dataset count."""
    with open_run(run_path) as f:
        freqs, h, _, info = read_frf(f)
    if info["count"] == 0 or len(freqs) == 0:
        raise ExportError(f"{run_path}: no identified FRF in this run")
    sets = frf_datasets(freqs, h, info["run_uid"], info["method"], binary)
    out = Path(out_path)
    if out.exists():
        out.unlink()
    uff = pyuff.UFF(str(out))
    uff.write_sets(sets, mode="add")
    return len(sets)


def read_uff58(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(freqs_hz (n,), H (n, 6, 6)) back from a file written by export_uff58."""
    sets = pyuff.UFF(str(path)).read_sets()
    sets = sets if isinstance(sets, list) else [sets]
    freqs = np.asarray(sets[0]["x"], dtype=np.float64)
    h = np.full((len(freqs), 6, 6), np.nan, dtype=complex)
    for s in sets:
        if int(s["type"]) == 58:
            h[:, int(s["rsp_dir"]) - 1, int(s["ref_node"]) - LEG_NODE0 - 1] = s["data"]
    return freqs, h


CSV_COLUMNS = ["iteration", "final", "k", "axis", "freq_hz", "target", "actual", "unit",
               "target_op", "actual_op", "unit_op", "phase_rad", "error_pct", "offaxis_pct",
               "status"]


def export_csv(run_path: str | Path, out_path: str | Path) -> int:
    """Write the run's line results (SI and operator units); returns the row count."""
    with open_run(run_path) as f:
        rows = read_results(f)
    if not rows:
        raise ExportError(f"{run_path}: no line results in this run")
    with open(out_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        w.writeheader()
        for r in rows:
            rot = r["axis"].startswith("r")
            scale = 1e3 if rot else 1.0 / MG_M_S2
            w.writerow({**{c: r[c] for c in CSV_COLUMNS if c in r},
                        "unit": "rad/s^2" if rot else "m/s^2",
                        "target_op": r["target"] * scale, "actual_op": r["actual"] * scale,
                        "unit_op": "mrad/s^2" if rot else "mg"})
    return len(rows)
