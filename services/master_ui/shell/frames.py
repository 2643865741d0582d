"""JSON frames for the browser, built from a LabView snapshot at a bounded rate.

`status_frame` (services, controller, task, counters, new events) and `live_frame` (time
window, spectrum, line estimates, all in mg and mrad/s^2, reduced to a bounded number of
points) are plain dicts; `web.py` serialises each once and fans it out to every client.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from microvib.master_ui.core import results as res
from microvib.master_ui.core.live import auto_window_s, enabled_buttons, envelope, reduce_spectrum
from microvib.master_ui.core.units import SCALE_SI
from microvib.master_ui.shell.hub import LabView
from microvib.proto import messages as m
from microvib.proto.messages import to_builtins
from microvib.proto.states import ACTIVE
from microvib.proto.testspec import TARGET_FIELDS

SERVICES = ("controller", "plant", "daq", "ui")


def _r(a: np.ndarray, digits: int = 5) -> list[Any]:
    """An array as nested lists with `digits` significant digits (JSON size)."""
    out = np.asarray(a, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(out == 0, 1.0, 10.0 ** (digits - 1 - np.floor(np.log10(np.abs(out)))))
    rounded = np.where(np.isfinite(out), np.round(out * scale) / scale, 0.0)
    return rounded.tolist()


def controller_json(st: m.ControllerStatus | None) -> dict[str, Any] | None:
    return None if st is None else to_builtins(st)  # type: ignore[return-value]


def status_frame(view: LabView, since_event: int, ui_counters: dict[str, int]
                 ) -> dict[str, Any]:
    """Everything the status panels show; events newer than `since_event`."""
    with view.lock:
        alive = set(view.alive)
        events = [e for e in view.events if e["id"] > since_event]
        plant_status = to_builtins(view.plant_status) if view.plant_status else None
        daq_status = to_builtins(view.daq_status) if view.daq_status else None
        versions = dict(view.versions)
        received = dict(view.received)
        run = view.current_run
        loaded = view.loaded_spec_json
    st = view.follower.status
    ctl_alive = "controller" in alive
    return {
        "type": "status",
        "services": {s: s in alive for s in SERVICES},
        "others": sorted(alive - set(SERVICES)),
        "controller": controller_json(st) if ctl_alive else None,
        "buttons": enabled_buttons(st.sequencer_state if st else None, ctl_alive),
        "plant_status": plant_status, "daq_status": daq_status,
        "events": events, "versions": versions,
        "run": {k: run[k] for k in ("run_uid", "test", "kind", "exit_status", "frf_fill")
                if k in run} if run else None,
        "loaded_test": _spec_name(loaded),
        "ui": {**ui_counters, "commands_sent": view.client.sent,
               "decode_errors": dict(view.link.decode_errors), "received": received},
    }


def live_frame(view: LabView, window_s: float | None, hold: str = "auto",
               max_points: int = 800, f_max_hz: float | None = None) -> dict[str, Any]:
    """Time window and spectrum in operator units, at most max_points per axis.

    hold: "live" (the newest data), "dwell" (the steady state of the last run) or "auto"
    (live while something moves, the last dwell once the run has ended).
    """
    freqs = _active_freqs(view)
    st = view.follower.status
    moving = st is not None and st.sequencer_state in ACTIVE
    with view.lock:
        dwell = view.dwell
        use_dwell = dwell is not None and (hold == "dwell" or (hold == "auto" and not moving))
        win = window_s or auto_window_s(freqs)
        if dwell is not None and use_dwell:
            t0, y = dwell.window(win)
            rate = dwell.rate_hz
        else:
            t0, y = view.stream.window(win)
            rate = view.stream.rate_hz
        spec = view.spectrum
        lines = view.lines
        band = view.plant_info.band_hz if view.plant_info else [0.0, 300.0]
    frame: dict[str, Any] = {"type": "live", "window_s": win, "freqs_hz": freqs,
                             "source": "dwell" if use_dwell else "live"}
    if y.shape[0]:
        idx, yv = envelope(y, max_points)
        frame["time"] = {"t0_s": t0, "t_s": _r(idx / rate, 6), "y": _r(yv.T)}
    fmax = f_max_hz or 1.2 * float(band[1])
    if dwell is not None and use_dwell:
        f, a = reduce_spectrum(dwell.df_hz, dwell.spectrum_si, fmax, max_points)
        frame["spectrum"] = {"f_hz": _r(f, 6), "y": _r(a.T), "window": "flattop"}
    elif spec is not None:
        f, a = reduce_spectrum(spec.df_hz, spec.amplitude_array(), fmax, max_points)
        frame["spectrum"] = {"f_hz": _r(f, 6), "y": _r(a.T), "k_end": spec.k_end,
                             "window": spec.window}
    if lines is not None:
        frame["lines"] = [{"freq_hz": ln.freq_hz,
                           "amplitude": _r(np.asarray(ln.amplitude) / SCALE_SI)}
                          for ln in lines.lines]
    targets = _targets(view)
    if targets is not None:
        frame["targets"] = targets
        frame["line_errors"] = res.live_errors(targets["lines"], frame.get("lines", []))
    return frame


def _targets(view: LabView) -> dict[str, Any] | None:
    """The targets and bands of the running test (else the loaded one), operator units."""
    with view.lock:
        run = view.current_run
        text = run["spec_json"] if run and run.get("spec_json") else view.loaded_spec_json
    if not text:
        return None
    try:
        spec = json.loads(text)
        tol = {k: float(spec.get(k, d)) for k, d in (("alarm_pct", 5.0), ("abort_pct", 30.0))}
        lines = [{"freq_hz": float(ln["freq_hz"]),
                  "target": [float(ln.get(f, 0.0)) for f in TARGET_FIELDS]}
                 for ln in spec["lines"]]
    except (ValueError, KeyError, TypeError, AttributeError):
        return None
    return {"test": str(spec.get("name", "")), "lines": lines, **tol}


def _spec_name(spec_json: str) -> str:
    try:
        return str(json.loads(spec_json)["name"]) if spec_json else ""
    except (ValueError, KeyError, TypeError):
        return ""


def _active_freqs(view: LabView) -> list[float]:
    """Line frequencies of the test the UI loaded last (for the automatic time window)."""
    if not view.loaded_spec_json:
        return []
    try:
        return [float(ln["freq_hz"]) for ln in json.loads(view.loaded_spec_json)["lines"]]
    except (ValueError, KeyError, TypeError):
        return []


def frf_json(view: LabView) -> dict[str, Any] | None:
    """The FRF for the identification panel: |H| and phase (deg) per element, cond, coherence."""
    with view.lock:
        msg, table = view.frf_msg, view.frf
    if msg is None or table is None:
        return None
    cond = msg.cond_array()
    order = np.argsort(np.asarray(msg.freqs_hz))
    out: dict[str, Any] = {
        "run_uid": msg.run_uid, "method": msg.method, "emulated_s": msg.emulated_s,
        "freqs_hz": _r(table.freqs_hz, 6),
        "mag": _r(np.abs(table.h).transpose(1, 2, 0)),  # [i][j][f]
        "phase_deg": _r(np.degrees(np.angle(table.h)).transpose(1, 2, 0), 4),
        "cond": _r(cond[order]),
    }
    coherence = msg.coherence_array()
    if coherence is not None:
        out["coherence"] = _r(coherence[order].transpose(1, 2, 0), 4)
    return out


def sweep_json(view: LabView) -> dict[str, Any] | None:
    """The followed sweep's profile so far (core.sweep_live), None when none."""
    with view.lock:
        return view.sweep_live.frame()


def results_json(view: LabView) -> dict[str, Any] | None:
    with view.lock:
        r = view.results
    if r is None:
        return None
    rows = res.rows_from_results(r)
    return {"run_uid": r.run_uid, "test": r.test_name, "iteration": r.iteration,
            "final": r.final, "emulated_s": r.emulated_s,
            "rows": [{k: (v if not isinstance(v, float) or math.isfinite(v) else None)
                      for k, v in row.items()} for row in res.row_dicts(rows)],
            "identification": r.identification}
