"""Self-contained HTML reports of runs: figures (embedded PNG), results, spec, rig, version.

A report is built from `RunData` (one per test), which comes either from a DAQ recording
(`recording.py`) or from what `microvib run` followed live (`report_for_outcomes`). The
file has no external reference at all: it opens offline.
"""

from __future__ import annotations

import dataclasses
import html
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import numpy as np

from microvib.master_ui import report_figures as figs
from microvib.master_ui.core import results as res
from microvib.master_ui.core.spectra import amplitude_spectrum, plot_window, steady_segment
from microvib.master_ui.core.units import SCALE_SI
from microvib.master_ui.core.validation import FrfTable


@dataclass
class RunData:
    """One test's data for a report. accel_si (n, 6) SI sampled at fs_hz starting at t0_s;
    end_index: sample index of the end of the dwell (None = end of record)."""

    test: str
    run_uid: str = ""
    spec: dict[str, Any] | None = None
    rows: list[res.Row] = field(default_factory=list)
    exit_status: str = ""
    reason: str = ""
    frf: FrfTable | None = None
    frf_method: str = ""
    cond: np.ndarray | None = None
    accel_si: np.ndarray | None = None
    fs_hz: float = 0.0
    t0_s: float = 0.0
    end_index: int | None = None
    rig: dict[str, Any] = field(default_factory=dict)
    rig_toml: str = ""
    versions: dict[str, str] = field(default_factory=dict)
    source: str = ""
    notes: list[str] = field(default_factory=list)
    kind: str = ""  # "test", "identification", "jog" (the run document's), "" unknown
    frf_fill: list[dict[str, Any]] = field(default_factory=list)  # per line: how H was got
    coherence: np.ndarray | None = None  # (F, 6, 6) like frf.h, when the method gives one
    sweep: list[dict[str, Any]] = field(default_factory=list)  # proto.runfile.read_sweep's

    @property
    def freqs_hz(self) -> list[float]:
        return [float(ln["freq_hz"]) for ln in (self.spec or {}).get("lines", [])]


def software_version() -> str:
    try:
        return metadata.version("microvib")
    except metadata.PackageNotFoundError:
        return "unknown"


CSS = """
body{font-family:sans-serif;margin:1.5em;color:#222;max-width:1100px}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #aaa;margin-top:2em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}th{background:#eee}
td.l,th.l{text-align:left}.fail{color:#b00000;font-weight:bold}.pass{color:#006400}.uncertain{color:#8a5a00;font-weight:bold}
pre{background:#f6f6f6;padding:.6em;font-size:.8em;overflow:auto;max-height:30em}
img{max-width:100%}.note{color:#555;font-size:.85em}
"""


def _e(x: object) -> str:
    return html.escape(str(x))


def rows_table(rows: Sequence[res.Row], without: Sequence[RunData] = ()) -> str:
    """The results table; runs in `without` (no results) get one row saying how they ended."""
    head = ("test", "axis", "freq (Hz)", "target", "actual", "unit", "error (%)",
            "off-axis (%)", "status")
    out = ["<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    for run in without:
        why = f"{run.exit_status or 'no results'}{': ' + run.reason if run.reason else ''}"
        ok = run.kind == "identification" and run.exit_status == "success"
        if run.kind == "identification":  # it has no result rows by design
            why = f"identification {why}"
        out.append(f"<tr><td class=l>{_e(run.test)}</td><td colspan=8 class='l "
                   f"{'pass' if ok else 'fail'}'>{_e(why)}</td></tr>")
    for r in rows:
        cls = {"pass": "pass", "uncertain": "uncertain"}.get(r.status, "fail")
        out.append(
            f"<tr><td class=l>{_e(r.test)}</td><td class=l>{_e(r.axis)}</td>"
            f"<td>{r.freq_hz:g}</td><td>{res.fmt_value(r.target, r.unit)}</td>"
            f"<td>{res.fmt_value(r.actual, r.unit)}</td>"
            f"<td class=l>{_e(r.unit)}</td><td>{r.error_pct:+.2f}</td>"
            f"<td>{r.offaxis_pct:.2f}</td><td class='l {cls}' title='u {r.uncertainty:.3g} "
            f"{_e(r.unit)}, window {r.window_s:g} s'>{_e(r.status.upper())}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(b64: str, alt: str) -> str:
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{b64}">'


def _targets(run: RunData) -> list[tuple[float, np.ndarray]]:
    from microvib.proto.testspec import TARGET_FIELDS

    return [(float(ln["freq_hz"]), np.array([float(ln.get(f, 0.0)) for f in TARGET_FIELDS]))
            for ln in (run.spec or {}).get("lines", [])]


def run_figures(run: RunData) -> list[str]:
    """The time-domain and spectrum figures of one run (empty without samples)."""
    if run.accel_si is None or run.accel_si.shape[0] < 16 or run.fs_hz <= 0:
        return []
    dwell = float((run.spec or {}).get("dwell_s", 2.0))
    seg = steady_segment(run.accel_si.shape[0], run.fs_hz, run.end_index, dwell)
    win = plot_window(seg, run.fs_hz, run.freqs_hz)
    y = run.accel_si[win] / SCALE_SI
    t = run.t0_s + np.arange(win.start, win.stop) / run.fs_hz
    out = [_img(figs.time_figure(t, y, f"{run.test}: time domain (dwell)"), "time domain")]
    f, amp = amplitude_spectrum(run.accel_si[seg], run.fs_hz)
    fmax = 1.25 * max(run.freqs_hz) if run.freqs_hz else None
    out.append(_img(figs.spectrum_figure(f, amp / SCALE_SI, f"{run.test}: amplitude spectrum "
                                         "(dwell, flattop)", _targets(run), fmax), "spectrum"))
    return out


def merged_frf(runs: Sequence[RunData]) -> tuple[FrfTable, np.ndarray | None, str] | None:
    """Every run's FRF lines in one table, sorted by frequency (a later run's line wins
    where two runs identified the same frequency), with cond and the methods used."""
    lines: dict[float, tuple[np.ndarray, float]] = {}
    methods: list[str] = []
    for run in runs:
        if run.frf is None:
            continue
        if run.frf_method and run.frf_method not in methods:
            methods.append(run.frf_method)
        for i, f in enumerate(run.frf.freqs_hz):
            c = float(run.cond[i]) if run.cond is not None and i < len(run.cond) else np.nan
            lines[round(float(f), 6)] = (run.frf.h[i], c)
    if not lines:
        return None
    freqs = np.array(sorted(lines))
    h = np.array([lines[f][0] for f in freqs])
    cond = np.array([lines[f][1] for f in freqs])
    return FrfTable(freqs_hz=freqs, h=h), cond, "+".join(methods) or "identified"


def frf_section(runs: Sequence[RunData]) -> str:
    """One FRF figure for the whole report (all identified lines of all runs)."""
    merged = merged_frf(runs)
    if merged is None:
        return "<p class=note>No FRF recorded.</p>"
    table, cond, method = merged
    title = f"FRF ({method}, {table.freqs_hz.size} lines)"
    return _img(figs.frf_figure(table.freqs_hz, table.h, cond, title), "FRF")


def _frf_note(run: RunData) -> str:
    if run.frf is None or run.frf.freqs_hz.size == 0:
        return "<p class=note>No FRF in this run.</p>"
    cond = "" if run.cond is None or not len(run.cond) else \
        f", cond {np.nanmin(run.cond):.3g} - {np.nanmax(run.cond):.3g}"
    return (f"<p class=note>FRF: {_e(run.frf_method or 'identified')}, "
            f"{run.frf.freqs_hz.size} line(s){cond}.</p>")


def _rig_section(run: RunData) -> str:
    parts = []
    if run.rig:
        simple = {k: v for k, v in run.rig.items()
                  if k not in ("channels", "jacobian", "rig_toml")}
        parts.append("<table>" + "".join(
            f"<tr><th class=l>{_e(k)}</th><td class=l>{_e(json.dumps(v))}</td></tr>"
            for k, v in simple.items()) + "</table>")
        if run.rig.get("channels"):
            parts.append(f"<p>{len(run.rig['channels'])} channels: " + ", ".join(
                _e(c["name"]) for c in run.rig["channels"]) + "</p>")
    if run.rig_toml:
        parts.append(f"<details><summary>rig description (TOML)</summary><pre>"
                     f"{_e(run.rig_toml)}</pre></details>")
    return "\n".join(parts) or "<p class=note>No rig description recorded.</p>"


def fill_notes(run: RunData) -> str:
    """The lines whose H was not measured at their own frequency, said in the report."""
    odd = [n for n in run.frf_fill if n.get("method") != "measured"]
    if not odd:
        return ""
    items = "".join(f"<li>{float(n.get('freq_hz', 0.0)):g} Hz: {_e(n.get('method', ''))}"
                    f"{' (' + _e(n.get('note', '')) + ')' if n.get('note') else ''}</li>"
                    for n in odd)
    return (f"<p class=fail>The FRF this test was driven from was not measured at "
            f"{len(odd)} of its lines (identify on the test's lines to measure them):</p>"
            f"<ul>{items}</ul>")


def ident_section(run: RunData, index: int, head: str) -> str:
    """An identification run: its FRF (magnitude, unwrapped phase, coherence, condition
    number), never dwell figures (nothing dwells in an identification)."""
    body = [head]
    if run.frf is None or run.frf.freqs_hz.size == 0:
        body.append("<p class=note>No FRF in this recording.</p>")
    else:
        body.append(_frf_note(run))
        body.append(_img(figs.ident_figure(run.frf.freqs_hz, run.frf.h, run.cond,
                                           run.coherence, f"{run.test}: identified FRF"),
                         "identified FRF"))
    return "\n".join(body)


def run_section(run: RunData, index: int) -> str:
    status = run.exit_status or ("success" if run.rows else "unknown")
    cls = "pass" if status == "success" else "fail"
    what = "identification" if run.kind == "identification" else "run"
    head = (f"<h2 id=run{index}>{index}. {_e(run.test)}</h2><p>{what} {_e(run.run_uid)}; "
            f"exit <span class={cls}>{_e(status)}</span>"
            f"{': ' + _e(run.reason) if run.reason else ''}; source {_e(run.source)}</p>")
    if run.kind == "identification":
        return ident_section(run, index, head)
    if run.sweep:  # a sweep: its profile, not line rows or dwell figures
        from microvib.master_ui.report_sweep import sweep_section

        return "\n".join([head, *sweep_section(run.sweep, run.spec, run.test),
                          _frf_note(run)])
    body = [head, rows_table(run.rows) if run.rows else "<p class=note>No results.</p>"]
    if notes := fill_notes(run):
        body.append(notes)
    body += run_figures(run) or ["<p class=note>No recorded samples: no time-domain or "
                                 "spectrum figure.</p>"]
    body.append(_frf_note(run))
    body += [f"<p class=note>{_e(n)}</p>" for n in run.notes]
    if run.spec:
        body.append("<details><summary>test spec</summary><pre>"
                    f"{_e(json.dumps(run.spec, indent=2))}</pre></details>")
    return "\n".join(body)


def render_html(runs: Sequence[RunData], title: str, units: str = "operator") -> str:
    """One self-contained HTML document for `runs` (summary table first); result rows in
    `units` (results.UNIT_SYSTEMS: operator, si, g)."""
    if units != "operator":
        runs = [dataclasses.replace(r, rows=res.in_units(r.rows, units)) for r in runs]
    all_rows = [r for run in runs for r in run.rows]
    versions = {"microvib": software_version()}
    for run in runs:
        versions.update(run.versions)
    toc = "".join(f"<li><a href='#run{i}'>{_e(r.test)}</a></li>"
                  for i, r in enumerate(runs, 1))
    doc = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{_e(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f"<p>generated {time.strftime('%Y-%m-%d %H:%M:%S')}; software " + ", ".join(
            f"{_e(k)} {_e(v)}" for k, v in versions.items()) + "</p>",
        "<h2>Results</h2>", rows_table(all_rows, [r for r in runs if not r.rows]),
        f"<pre>{_e(res.table_text(all_rows))}</pre>" if all_rows else "",
        f"<ol>{toc}</ol>" if len(runs) > 1 else "",
        "<h2>Identification</h2>", frf_section(runs),
        *(run_section(run, i) for i, run in enumerate(runs, 1)),
        "<h2>Rig</h2>", _rig_section(runs[0]) if runs else "",
        "</body></html>",
    ]
    return "\n".join(doc)
