"""The operator's station around the web app: who holds control, the events log, profiles.

Control: every page (browser tab) names itself with a station id (`X-Microvib-Station`,
kept in the tab's sessionStorage, so a reload is the same station). One station holds
control; the others observe: their commands are refused, naming the holder. The first
station to command a lab nobody controls takes control; taking it from another station is
an explicit request, and every change of hands goes into the controller's events log (a
`Note`), so the recording has it too.

Profiles: the editor's test saved as TOML in `profiles_dir` (one file per test name),
listed beside the bundled presets, downloadable, and uploadable from a file.
"""

from __future__ import annotations

import csv
import io
import logging
import re
import threading
import time
from pathlib import Path
from typing import Any

from microvib.master_ui.core.profiles import spec_toml
from microvib.master_ui.core.validation import issues_json, static_any
from microvib.proto import messages as m
from microvib.proto.sweepspec import AnySpec, parse_any
from microvib.proto.testspec import SpecError, specs_from_toml

log = logging.getLogger("microvib.ui")
STATION_HEADER = "x-microvib-station"
_STATION_RE = re.compile(r"^[A-Za-z0-9_-]{4,64}$")


def station_of(headers: Any, key: str = STATION_HEADER) -> str:
    """The station id a request names ('' when none or malformed): a header, or with
    key="station" a query parameter."""
    sid = str(headers.get(key, ""))
    return sid if _STATION_RE.match(sid) else ""


def short(station: str) -> str:
    return station[:8] if station else "-"


class Control:
    """Which station holds control. Thread-safe; `note(kind, message)` logs a change."""

    def __init__(self, note: Any) -> None:
        self._lock = threading.Lock()
        self.holder = ""
        self.since = 0.0
        self._note = note

    def why_not(self, station: str) -> str:
        """'' when `station` may command (taking control of a free lab), else why not."""
        if not station:
            return ("no station id (X-Microvib-Station header): commands come from a "
                    "page of this UI")
        with self._lock:
            if self.holder and self.holder != station:
                return (f"station {short(self.holder)} holds control: take control on "
                        "this page first (the take-over is logged)")
            if self.holder:
                return ""
            self.holder, self.since = station, time.time()
        self._note("control_taken", f"station {short(station)} took control (lab was free)")
        return ""

    def note_estop(self, station: str) -> None:
        """An emergency stop from `station`, holder or not: logged with who sent it."""
        with self._lock:
            holder = self.holder
        if holder != station:
            self._note("estop", f"station {short(station)} sent an emergency stop"
                       + (f" (station {short(holder)} holds control)" if holder else ""))

    def take(self, station: str) -> str:
        """Give control to `station`; the previous holder ('' if none)."""
        with self._lock:
            previous, self.holder, self.since = self.holder, station, time.time()
        if previous != station:
            self._note("control_taken", f"station {short(station)} took control"
                       + (f" from station {short(previous)}" if previous else ""))
        return previous

    def state(self, station: str) -> dict[str, Any]:
        with self._lock:
            return {"holder": short(self.holder), "held": bool(self.holder),
                    "you": bool(station) and station == self.holder, "since": self.since}


def note_sender(view: Any) -> Any:
    """A Control note function: a Note to the controller (its log and the recording), or
    a UI event when no controller answers (the change of hands is never unlogged)."""
    def note(kind: str, message: str) -> None:
        try:
            reply = view.client.send(m.Note(kind=kind,
                                            message=message))
            if reply.ok:
                return
            why = reply.error
        except TimeoutError as exc:
            why = str(exc)
        view._add_event({"source": "ui", "kind": kind, "severity": "info", "k": None,
                         "message": f"{message} (controller log: {why})"})
    return note


def events_csv(events: list[dict[str, Any]]) -> str:
    """The events log as CSV: id, wall time (UTC ISO), emulated time (s), source, kind,
    severity, message."""
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(["id", "wall_utc", "t_s", "source", "kind", "severity", "message"])
    for e in events:
        wall = e.get("wall")
        k = e.get("k")
        w.writerow([e.get("id", ""),
                    time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(wall)) if wall else "",
                    f"{k / m.TICK_RATE_HZ:.4f}" if isinstance(k, int) else "",
                    e.get("source", ""), e.get("kind", ""), e.get("severity", ""),
                    e.get("message", "")])
    return out.getvalue()


class Profiles:
    """Saved test profiles: `<name>.toml` files in one directory."""

    def __init__(self, directory: Path) -> None:
        self.dir = directory

    def listing(self) -> dict[str, list[dict[str, Any]]]:
        """name -> [spec as JSON dict], like the presets; unreadable files are skipped."""
        out: dict[str, list[dict[str, Any]]] = {}
        for path in sorted(self.dir.glob("*.toml")) if self.dir.is_dir() else []:
            try:
                out[path.stem] = [s.model_dump(mode="json")
                                  for s in specs_of(path.read_text(), str(path))]
            except (SpecError, OSError) as exc:
                log.warning("profile %s: %s", path, exc)
        return out

    def save(self, data: Any) -> tuple[int, dict[str, Any]]:
        """Validate (every static problem at once) and write; (HTTP status, reply)."""
        spec, issues = static_any(data)
        if spec is None:
            return 422, {"ok": False, "issues": issues_json(issues)}
        self.dir.mkdir(parents=True, exist_ok=True)
        path = self.dir / f"{spec.name}.toml"  # the name is [A-Za-z0-9_.-]+: no path tricks
        path.write_text(spec_toml(spec))
        return 200, {"ok": True, "name": spec.name, "path": str(path)}

    def toml_of(self, data: Any) -> tuple[str | None, list[dict[str, str]]]:
        spec, issues = static_any(data)
        return (spec_toml(spec) if spec is not None else None), issues_json(issues)


def specs_of(text: str, where: str) -> list[AnySpec]:
    """Line tests or sweeps from TOML text (one spec or a preset)."""
    return specs_from_toml(text, where, parse_any)


def parse_upload(text: str) -> tuple[int, dict[str, Any]]:
    """An uploaded profile (one test or a preset file): its specs, or the problem."""
    try:
        specs = specs_of(text, "uploaded file")
    except SpecError as exc:
        return 422, {"ok": False, "issues": [{"field": exc.field, "message": exc.message}]}
    return 200, {"ok": True, "specs": [s.model_dump(mode="json") for s in specs]}
