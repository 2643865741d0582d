"""Report data from the places a run leaves traces: its recording, or what was followed live."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from microvib.master_ui.core import results as res
from microvib.master_ui.core.validation import frf_table
from microvib.master_ui.report import RunData, render_html
from microvib.master_ui.report_data import load_recording
from microvib.master_ui.shell.plant import info_json
from microvib.proto import messages as m
from microvib.proto.runfile import RunFileError, find_run

log = logging.getLogger("microvib.ui")


def _live_data(test: str, run_uid: str, spec_json: str, results: m.ResultsMsg | None,
               frf: m.FrfMsg | None, info: m.PlantInfo | None) -> RunData:
    spec = json.loads(spec_json) if spec_json else None
    sweep = (spec or {}).get("mode") == "sweep"  # its profile is in the recording only
    run = RunData(test=test, run_uid=run_uid, spec=spec,
                  rows=res.rows_from_results(results) if results and not sweep else [],
                  source="live (no recording found)")
    if frf is not None and frf.freqs_hz:
        run.frf, run.frf_method = frf_table(frf), frf.method
        order = np.argsort(np.asarray(frf.freqs_hz))
        run.cond = frf.cond_array()[order]
    _add_rig(run, info)
    return run


def _add_rig(run: RunData, info: m.PlantInfo | None) -> None:
    if info is None:
        return
    run.rig = info_json(info)
    run.rig_toml = run.rig_toml or info.rig_toml
    if info.software_version:
        run.versions.setdefault("plant", info.software_version)


def _from_recording(path: str, info: m.PlantInfo | None) -> RunData | None:
    try:
        run = load_recording(path)
    except (RunFileError, OSError, KeyError, ValueError) as exc:
        log.warning("recording %s unreadable for the report: %s", path, exc)
        return None
    _add_rig(run, info)
    return run


def report_for_outcomes(outcomes: Sequence[Any], info: m.PlantInfo | None,
                        summary: res.RunSummary) -> str:
    """The HTML report of a `microvib run`: each test from its recording when there is one."""
    runs = []
    for o in outcomes:
        run = _from_recording(o.recording, info) if o.recording and Path(
            o.recording).is_file() else None
        if run is None or (run.run_uid and o.run_uid and run.run_uid != o.run_uid):
            run = _live_data(o.spec.name, o.run_uid, o.spec.model_dump_json(), o.results,
                             o.frf, info)
        run.exit_status = run.exit_status or o.state.lower()
        run.reason = run.reason or o.reason
        run.frf_fill = run.frf_fill or list(o.frf_fill)
        run.kind = run.kind or "test"
        if o.results is not None and not run.rows and not run.sweep \
                and (run.spec or {}).get("mode") != "sweep":
            run.rows = res.rows_from_results(o.results)
        runs.append(run)
    title = (f"microvib run {summary.test}: emulated {summary.emulated_s:.1f} s in "
             f"{summary.wall_s:.1f} s wall")
    return render_html(runs, title)


def report_for_ref(ref: str, recordings_dir: Path, live_runs: dict[str, dict[str, Any]],
                   info: m.PlantInfo | None, frf: m.FrfMsg | None) -> tuple[str, str]:
    """(html, file name) for a run uid or recording name; LookupError if neither is known."""
    try:
        path = find_run(ref, recordings_dir)
    except RunFileError:
        path = None
    if path is not None and path.resolve().parent != Path(recordings_dir).resolve():
        # Only the recordings folder is served: a name or path that resolves elsewhere (the
        # UI's working directory, ../) is not a run of this lab.
        raise LookupError(f"{ref}: not a recording in the recordings folder")
    if path is not None:
        run = _from_recording(str(path), info)
        if run is not None:
            return render_html([run], f"microvib report {run.test}"), f"{path.stem}.html"
    live = live_runs.get(ref)
    if live is None:
        raise LookupError(f"{ref}: no recording and no run with that uid")
    run = _live_data(live["test"], ref, live.get("spec_json", ""), live.get("results"),
                     frf if frf is not None and frf.run_uid == ref else None, info)
    run.exit_status, run.reason = live.get("exit_status", ""), live.get("reason", "")
    meta = live.get("metadata") or {}
    run.kind, run.frf_fill = str(meta.get("kind", "")), list(meta.get("frf_fill", []) or [])
    return render_html([run], f"microvib report {run.test}"), f"{ref}.html"
