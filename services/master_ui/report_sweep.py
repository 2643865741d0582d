"""The report's part for a sweep run: the measured profile against the reference, on a
log frequency axis, with the alarm and abort bands and the notched regions shaded, and
the figures of each pass (proto.runfile.read_sweep's layout: freq_hz (n,), target,
actual, phase_rad (n, 6) SI, summary of the "sweep_pass" event).

The reference drawn is the spec's (proto.sweepspec), the dashed line the notched one the
controller held the response to; the summary table is the controller's figures.
"""

from __future__ import annotations

import html
import json
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from microvib.master_ui.core.units import LABELS, SCALE_SI, UNITS
from microvib.master_ui.report_figures import _png
from microvib.proto.messages import AXES
from microvib.proto.sweepspec import SweepSpec, parse_any


def _spec(spec: dict[str, Any] | None) -> SweepSpec | None:
    if not spec or spec.get("mode") != "sweep":
        return None
    try:
        out = parse_any(spec)
    except ValueError:
        return None
    return out if isinstance(out, SweepSpec) else None


def profile_figure(prof: dict[str, Any], spec: SweepSpec, title: str) -> str:
    """Amplitude (operator units, log-log) and phase of every axis with a reference over
    one pass: measured, reference, notched reference, +/- alarm and abort bands, notched
    bands shaded."""
    axes = spec.axis_index()
    f = np.asarray(prof["freq_hz"], float)
    order = np.argsort(f)
    f = f[order]
    limits = prof.get("limits", {})
    fig = Figure(figsize=(10, 2.6 * (len(axes) + bool(limits)) + 1.0))
    grid = fig.subplots(len(axes) + bool(limits), 2, squeeze=False, sharex=True)
    if limits:
        _limit_rows(grid[-1], f, order, limits)
    fig.suptitle(title, fontsize=11)
    f_ref = np.geomspace(spec.start_hz, spec.end_hz, 400)
    ref = np.abs(spec.reference_si(f_ref))
    bands = prof.get("summary", {}).get("notched_bands", [])
    for row, a in enumerate(axes):
        amp_ax, ph_ax = grid[row]
        scale = SCALE_SI[a]
        r = ref[:, a] / scale
        for db, style in ((spec.alarm_db, ":"), (spec.abort_db, "--")):
            for sign in (1, -1):
                amp_ax.plot(f_ref, r * 10 ** (sign * db / 20), style, color="#c00000",
                            lw=0.7)
        amp_ax.plot(f_ref, r, color="#404040", lw=1.0, label="reference")
        amp_ax.plot(f, np.asarray(prof["target"])[order, a] / scale, "--", color="#808080",
                    lw=0.8, label="notched reference")
        amp_ax.plot(f, np.asarray(prof["actual"])[order, a] / scale, color="#1f4e79",
                    lw=1.1, label="measured")
        for b in bands:
            for axx in (amp_ax, ph_ax):
                axx.axvspan(b["lo_hz"], b["hi_hz"], color="#ffcc66", alpha=0.35, lw=0)
        ph_ax.plot(f, np.degrees(np.asarray(prof["phase_rad"])[order, a]), color="#1f4e79",
                   lw=0.9)
        for axx in (amp_ax, ph_ax):
            axx.set_xscale("log")
            axx.grid(True, which="both", lw=0.3)
            axx.tick_params(labelsize=7)
        amp_ax.set_yscale("log")
        amp_ax.set_ylabel(f"{LABELS[a]} ({UNITS[a]})", fontsize=8)
        ph_ax.set_ylabel(f"{LABELS[a]} phase (deg)", fontsize=8)
        if row == 0:
            amp_ax.legend(fontsize=7, loc="best")
    for axx in grid[-1]:
        axx.set_xlabel("frequency (Hz)", fontsize=8)
    return _png(fig)


def _limit_rows(row: Any, f: np.ndarray, order: np.ndarray, limits: dict[str, Any]) -> None:
    """The limit channels (read_sweep's "limits"): value and limit profile per channel
    (operator units: N, mg, mrad/s^2) and their ratio."""
    amp_ax, ratio_ax = row
    for name, ch in limits.items():
        unit = ch["unit"]
        k, op = (1.0, "N") if unit == "N" else (1e3, "mrad/s^2") if unit == "rad/s^2" \
            else (1.0 / SCALE_SI[0], "mg")
        v, lim = np.asarray(ch["value"])[order] * k, np.asarray(ch["limit"])[order] * k
        line, = amp_ax.plot(f, v, lw=1.0, label=f"{name} ({op})")
        amp_ax.plot(f, lim, "--", color=line.get_color(), lw=0.8)
        ratio_ax.plot(f, v / np.maximum(lim, 1e-300), color=line.get_color(), lw=0.9)
    ratio_ax.axhline(1.0, color="#c00000", lw=0.7)
    ratio_ax.axhline(1.05, color="#c00000", lw=0.7, ls=":")
    for axx in row:
        axx.set_xscale("log")
        axx.grid(True, which="both", lw=0.3)
        axx.tick_params(labelsize=7)
    amp_ax.set_yscale("log")
    amp_ax.set_ylabel("limit channels (dashed: limit)", fontsize=8)
    ratio_ax.set_ylabel("value / limit", fontsize=8)
    amp_ax.legend(fontsize=7, loc="best")


def summary_table(passes: list[dict[str, Any]]) -> str:
    """The controller's figures per pass and axis, with the notched bands."""
    out = ["<table><tr><th>pass</th><th>from-to Hz</th><th>axis</th><th>max |dev| dB</th>"
           "<th>off modes dB</th><th>in notches dB</th><th class=l>notched bands</th></tr>"]

    def fmt(x: object) -> str:
        return f"{x:.3f}" if isinstance(x, float) else "-"

    for p in passes:
        s = p.get("summary", {})
        bands = ", ".join(f"{b['lo_hz']:.4g}-{b['hi_hz']:.4g} Hz ({b['depth_db']:.1f} dB)"
                          for b in s.get("notched_bands", [])) or "none"
        ratios = s.get("limit_ratio", {})
        if ratios:
            bands += "; largest value / limit: " + ", ".join(
                f"{n} {r:.3f}" for n, r in ratios.items())
        for axis, fig in s.get("axes", {}).items():
            out.append(f"<tr><td>{int(p['pass']) + 1}</td><td>{p.get('from_hz')}-"
                       f"{p.get('to_hz')}</td><td>{html.escape(axis)}</td>"
                       f"<td>{fmt(fig.get('max_abs_dev_db'))}</td>"
                       f"<td>{fmt(fig.get('max_abs_dev_db_off_modes'))}</td>"
                       f"<td>{fmt(fig.get('max_abs_dev_db_notched'))}</td>"
                       f"<td class=l>{html.escape(bands)}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def sweep_section(passes: list[dict[str, Any]], spec_json: dict[str, Any] | None,
                  test: str) -> list[str]:
    """The HTML parts of a sweep run (empty when the spec is not a sweep's)."""
    spec = _spec(spec_json)
    if spec is None or not passes:
        return []
    zones = passes[0].get("summary", {}).get("mode_zones_hz", [])
    parts = [summary_table(passes),
             f"<p class=note>Deviations in dB of the measured profile from the reference; "
             f"notched points excluded from max |dev| (the reference was lowered there on "
             f"purpose); 'off modes' also leaves out the zones around the rig's modes "
             f"{html.escape(json.dumps([[round(a, 3), round(b, 3)] for a, b in zones]))} Hz; "
             f"compression {spec.compression:g}. Shaded: notched bands.</p>"]
    for p in passes:
        title = (f"{test}: pass {int(p['pass']) + 1} {p.get('from_hz')}->{p.get('to_hz')} Hz "
                 f"({spec.rate_oct_min or spec.rate_hz_s or spec.duration_s} "
                 f"{'oct/min' if spec.rate_oct_min else 'Hz/s' if spec.rate_hz_s else 's'})")
        parts.append(f'<img alt="sweep profile" src="data:image/png;base64,'
                     f'{profile_figure(p, spec, title)}">')
    return parts


__all__ = ["AXES", "profile_figure", "summary_table", "sweep_section"]
