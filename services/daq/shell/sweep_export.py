"""A sweep's transfer from the platform to every channel, exported as UFF58.

In each recorded profile point's window (proto.runfile.read_sweep), the transfer from
the platform's axis (the DAQ's recorded 6-DOF acceleration at O, /accel6) to every raw
channel (volts calibrated with the channel table to m/s^2 along its direction) by
daq.core.transfer. One dataset per pass and channel: function type 4 (FRF), response
node 10 + channel index with the channel's main direction (1-3: X, Y, Z), reference node
1 (O) and direction of the axis (1-6), abscissa the points' frequencies (Hz, uneven).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyuff

from microvib.daq.core.transfer import analytic, window_transfer
from microvib.daq.shell.export import ExportError
from microvib.proto.messages import AXES
from microvib.proto.runfile import open_run, read_stream, read_sweep, text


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
