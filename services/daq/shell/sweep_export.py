"""A sweep's recorded profile as CSV, and its transfer from the platform to every
channel as UFF58.

CSV (`export_sweep_csv`): one row per pass, point and axis with a reference or a
limit channel: the measured amplitude and phase, the reference, the notched reference,
the notch and, per limit channel, its value and limit (SI and operator units).

In each recorded profile point's window (proto.runfile.read_sweep), the transfer from
the platform's axis (the DAQ's recorded 6-DOF acceleration at O, /accel6) to every raw
channel (volts calibrated with the channel table to m/s^2 along its direction) by
daq.core.transfer. One dataset per pass and channel: function type 4 (FRF), response
node 10 + channel index with the channel's main direction (1-3: X, Y, Z), reference node
1 (O) and direction of the axis (1-6), abscissa the points' frequencies (Hz, uneven).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pyuff

from microvib.daq.core.transfer import analytic, window_transfer
from microvib.daq.shell.export import ExportError
from microvib.proto.messages import AXES
from microvib.proto.runfile import open_run, read_stream, read_sweep, text
from microvib.proto.testspec import AXIS_SCALE, AXIS_UNIT

SWEEP_CSV_COLUMNS = ["pass", "freq_hz", "channel", "kind", "value", "reference", "target",
                     "limit", "unit", "value_op", "reference_op", "target_op", "limit_op",
                     "unit_op", "phase_deg", "notch", "notched", "status", "window_k0",
                     "window_s"]


def _profile_rows(p: dict[str, object], axes: list[int]) -> list[dict[str, object]]:
    """A pass's CSV rows (read_sweep's dict): the swept axes, then the limit channels."""
    out: list[dict[str, object]] = []
    f = np.asarray(p["freq_hz"], float)
    notch = np.asarray(p.get("notch", np.full(len(f), np.nan)), float)
    ref = np.asarray(p.get("reference", np.full((len(f), 6), np.nan)), float)
    limits = p.get("limits", {})
    assert isinstance(limits, dict)
    for i, fi in enumerate(f):
        common = {"pass": p["pass"], "freq_hz": fi, "notch": notch[i],
                  "notched": bool(np.asarray(p.get("notched", notch < 1.0))[i]),
                  "window_k0": np.asarray(p["window_k0"])[i],
                  "window_s": np.asarray(p["window_s"])[i]}
        for a in axes:
            k = 1.0 / AXIS_SCALE[a]
            act, tgt = np.asarray(p["actual"])[i, a], np.asarray(p["target"])[i, a]
            out.append({**common, "channel": AXES[a], "kind": "axis", "value": act,
                        "reference": ref[i, a], "target": tgt,
                        "unit": "m/s^2" if a < 3 else "rad/s^2", "value_op": act * k,
                        "reference_op": ref[i, a] * k, "target_op": tgt * k,
                        "unit_op": AXIS_UNIT[a],
                        "phase_deg": float(np.degrees(np.asarray(p["phase_rad"])[i, a])),
                        "status": np.asarray(p["status"])[i, a]})
        for name, ch in limits.items():
            unit = str(ch["unit"])
            k = 1.0 if unit == "N" else 1e3 if unit == "rad/s^2" else 1.0 / AXIS_SCALE[0]
            val, lim = float(ch["value"][i]), float(ch["limit"][i])
            out.append({**common, "channel": name, "kind": "limit", "value": val,
                        "limit": lim, "unit": unit, "value_op": val * k, "limit_op": lim * k,
                        "unit_op": "N" if unit == "N" else "mrad/s^2" if k == 1e3 else "mg"})
    return out


def export_sweep_csv(run_path: str | Path, out_path: str | Path) -> int:
    """Write the sweep's profile (module text); returns the row count."""
    with open_run(run_path) as f:
        passes = read_sweep(f)
    if not passes:
        raise ExportError(f"{run_path}: not a sweep (no sweep profile recorded)")
    axes = sorted({AXES.index(a) for p in passes for a in p["summary"].get("axes", {})}) \
        or [a for a in range(6) if np.any(np.asarray(passes[0]["target"])[:, a] > 0)]
    rows = [r for p in passes for r in _profile_rows(p, axes)]
    with open(out_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=SWEEP_CSV_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    return len(rows)


def sweep_transfer(run_path: str | Path, axis: str | None = None
                   ) -> tuple[str, list[str], list[dict[str, object]]]:
    """(axis, channel names, per pass {"pass", "freq_hz" (n,), "t" (n, C) complex})."""
    with open_run(run_path) as f:
        passes = read_sweep(f)
        if not passes:
            raise ExportError(f"{run_path}: not a sweep (no sweep profile recorded)")
        if axis is None:
            axes = [a for a in passes[0]["summary"].get("axes", {})]
            axis = axes[0] if axes else "x"
        if axis not in AXES:
            raise ExportError(f"axis {axis!r}: one of {', '.join(AXES)}")
        k6, acc6 = read_stream(f, "accel6")
        ch = f["channels"]
        names = [text(n) for n in ch["name"][:]]
        sens = np.asarray(ch["sensitivity_v_per_m_s2"], float)
        ks = np.asarray(f["sensors/k"])
        volts = np.asarray(f["sensors/volts"])
    keep = ks >= 0
    ks, chans = ks[keep], volts[keep] / sens[None, :]
    common, i6, i_s = np.intersect1d(k6, ks, return_indices=True)
    z = analytic(acc6[i6, AXES.index(axis)])
    chans = chans[i_s]
    out = []
    for p in passes:
        t = []
        for k0, w in zip(p["window_k0"], p["window_s"], strict=True):
            a = int(np.searchsorted(common, k0))
            n = round(float(w) * 5000)
            t.append(window_transfer(z[a:a + n], chans[a:a + n]))
        out.append({"pass": p["pass"], "freq_hz": np.asarray(p["freq_hz"], float),
                    "t": np.array(t)})
    return axis, names, out


def export_sweep_uff58(run_path: str | Path, out_path: str | Path, axis: str | None = None,
                       binary: bool = True) -> int:
    """Write the transfers to out_path (replaced); returns the dataset count."""
    with open_run(run_path) as f:
        direction = np.asarray(f["channels/direction"], float)
        run_uid = text(f.attrs["run_uid"])
    axis, names, passes = sweep_transfer(run_path, axis)
    a = AXES.index(axis)
    unit = "m/s^2/(m/s^2)" if a < 3 else "m/s^2/(rad/s^2)"
    sets = []
    for p in passes:
        order = np.argsort(p["freq_hz"])  # type: ignore[arg-type]
        freqs = np.asarray(p["freq_hz"])[order]
        if len(freqs) < 2:
            continue
        for c, name in enumerate(names):
            sets.append(pyuff.prepare_58(
                binary=int(binary), func_type=4, rsp_node=10 + c,
                rsp_dir=int(np.argmax(np.abs(direction[c]))) + 1, ref_node=1, ref_dir=a + 1,
                rsp_ent_name=name[:10], ref_ent_name="O",
                id1=f"microvib sweep transfer {axis} -> {name}"[:80],
                id2=f"run {run_uid}"[:80], id3=f"pass {int(p['pass']) + 1}"[:80],  # type: ignore[call-overload]
                id4="channel acceleration per platform acceleration at O", id5="SI units",
                abscissa_spacing=0, abscissa_spec_data_type=18, ordinate_spec_data_type=12,
                orddenom_spec_data_type=12, abscissa_axis_units_lab="Hz",
                ordinate_axis_units_lab=unit,
                data=np.ascontiguousarray(np.asarray(p["t"])[order, c]).astype(complex),
                x=freqs.astype(np.float64)))
    if not sets:
        raise ExportError(f"{run_path}: no sweep pass with 2 or more profile points")
    out = Path(out_path)
    if out.exists():
        out.unlink()
    pyuff.UFF(str(out)).write_sets(sets, mode="add")
    return len(sets)
