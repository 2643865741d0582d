"""The run history: runs the UI followed (run documents, results) and the run files on disk."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from microvib.master_ui.core import results as res
from microvib.master_ui.shell.hub import LabView
from microvib.proto.runfile import SUFFIXES, list_runs


def history_json(view: LabView, recordings_dir: Path) -> dict[str, Any]:
    """Runs newest first, each with its recording (if found on disk) and a report link."""
    files = [r.as_dict() for r in reversed(list_runs(recordings_dir))]  # newest first
    by_uid = {f["run_uid"]: f for f in files}
    with view.lock:
        live = [dict(r) for r in view.runs.values()]
    runs = []
    for r in reversed(live):
        results = r.get("results")
        rows = res.rows_from_results(results) if results is not None else []
        rec = by_uid.pop(r["run_uid"], None)
        runs.append({
            "run_uid": r["run_uid"], "test": r["test"], "exit_status": r["exit_status"],
            "kind": str((r.get("metadata") or {}).get("kind", "")),
            "reason": r["reason"], "started": r["started"],
            "max_error_pct": max((abs(x.error_pct) for x in rows), default=None),
            "passed": bool(rows) and all(x.passed for x in rows),
            "recording": rec["name"] if rec else None,
            "report": f"/api/report/{r['run_uid']}",
        })
    for f in files:  # recordings of runs this UI did not follow
        if f["run_uid"] in by_uid:
            runs.append({"run_uid": f["run_uid"], "test": f["test"], "kind": f.get("kind", ""),
                         "exit_status": f["status"], "reason": f["reason"],
                         "started": f["start"], "max_error_pct": None, "passed": None,
                         "recording": f["name"], "report": f"/api/report/{f['name']}"})
    return {"recordings_dir": str(recordings_dir), "runs": runs}


def safe_recording(recordings_dir: Path, name: str) -> Path | None:
    """The run file `name` inside recordings_dir only (no path tricks), or None."""
    if "/" in name or "\\" in name or name.startswith(".") or Path(name).suffix not in SUFFIXES:
        return None
    path = (recordings_dir / name).resolve()
    if path.parent != recordings_dir.resolve() or not path.is_file():
        return None
    return path


def report_for(view: LabView, recordings_dir: Path, ref: str) -> tuple[str, str]:
    from microvib.master_ui.shell.reports import report_for_ref  # matplotlib: on demand

    with view.lock:
        runs = {uid: dict(r) for uid, r in view.runs.items()}
        info, frf = view.plant_info, view.frf_msg
    return report_for_ref(ref, recordings_dir, runs, info, frf)
