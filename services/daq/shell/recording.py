"""Run recording lifecycle: a file opens on a RunDoc "start" and closes on "stop", on a lost
controller, on a new start, or when the DAQ ends (SIGTERM). A disk error never stops the
acquisition: the recording is abandoned, the error reported, accel6 keeps flowing.

A run's file holds exactly its ticks [start k, stop k): blocks are cut to that window, and
after the stop document the file stays open until the sensor blocks still in flight up to
the stop tick have arrived (at most `close_linger_s` of wall time: a dead plant sends none),
so the same run always records the same data. Events are kept when k_start <= k < k_stop
(one stamped k_stop, like the sequencer's move at the end, belongs with the next run); the
few that arrive just before the start document (another topic) come from a short history."""

from __future__ import annotations

import datetime as dt
import functools
import logging
import re
from collections import deque
from collections.abc import Callable
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.daq.shell.runfile_writer import RunFileWriter, RunMeta
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m

log = logging.getLogger("microvib.daq.recording")
GRACE_S = 0.2  # wall s a finished run stays open for stragglers on other topics
HOLD_TICKS = 5000  # events are written once the sensor stream is 1 s (emulated) past them


@functools.cache
def software_version() -> str:
    """Looked up once (a metadata search of sys.path, not for the start of every run)."""
    try:
        return importlib_metadata.version("microvib")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def wall_time_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


def run_file_name(start_iso: str, test_name: str, run_uid: str) -> str:
    stamp = re.sub(r"[^0-9T]", "", start_iso.split(".")[0])
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", test_name).strip("-")[:40] or "run"
    uid = re.sub(r"[^A-Za-z0-9_-]+", "-", run_uid).strip("-")[:32] or "nouid"
    return f"{stamp}_{safe}_{uid}.h5"


def lines_from(doc: m.RunDoc) -> tuple[float, ...]:
    """The active lines (Hz) of a start document; invalid entries are ignored."""
    raw = doc.metadata.get("lines_hz", [])
    if not isinstance(raw, list | tuple):
        return ()
    out = []
    for v in raw:
        if isinstance(v, int | float) and not isinstance(v, bool) and 0 < v < 1e5:
            out.append(float(v))
    return tuple(dict.fromkeys(out))


class Recording:
    """Owns the current RunFileWriter (if any). Callers hold the service lock."""

    def __init__(self, settings: DaqSettings, info: m.PlantInfo, table: ChannelTable,
                 emit: Callable[..., None]) -> None:
        self.settings = settings
        self.info = info
        self.table = table
        self.emit = emit  # (kind, message, severity, data[, k]) -> publishes a DAQ event
        self.rec: RunFileWriter | None = None
        self.last_frf: m.FrfMsg | None = None
        self.applied_seen: bool | None = None
        self.truth_seen: bool | None = None  # the latest sensor block carried accel6_true
        self.failures = 0
        self.k_start = 0
        self.k_stop: int | None = None
        self.pending: tuple[str, str, int, float] | None = None  # status, reason, k, t_stop
        self.recent_events: deque[m.Event] = deque(maxlen=64)
        self._held: list[m.Event] = []  # events of this run not written yet
        software_version()  # looked up now, not at the start of the first run

    @property
    def path(self) -> str:
        return str(self.rec.path) if self.rec is not None else ""

    def open(self, doc: m.RunDoc, matrix_v: np.ndarray, cond: float) -> None:
        if self.rec is not None:
            self.close("superseded", f"new run {doc.run_uid} started", doc.k)
        self.k_start, self.k_stop = doc.k, None
        if not self.settings.recording.enabled:
            return
        start = wall_time_iso()
        seeds: dict[str, Any] = {"plant_seed": self.info.seed}
        if isinstance(doc.metadata.get("seeds"), dict):
            seeds.update(doc.metadata["seeds"])
        meta = RunMeta(run_uid=doc.run_uid, test_name=doc.test_name, start_k=doc.k,
                       start_wall_time=start, rig=self.info.rig,
                       software_version=software_version(), spec_json=doc.spec_json,
                       rig_toml=self.info.rig_toml, plant_kind=self.info.kind,
                       plant_software_version=self.info.software_version,
                       lines_hz=lines_from(doc), metadata=dict(doc.metadata), seeds=seeds)
        directory = Path(self.settings.recordings_dir)
        try:
            directory.mkdir(parents=True, exist_ok=True)
            path = directory / run_file_name(start, doc.test_name, doc.run_uid)
            n = 1
            while path.exists():
                n += 1
                path = path.with_name(f"{path.stem.rsplit('~', 1)[0]}~{n}.h5")
            self.rec = RunFileWriter(path, meta, self.table, matrix_v, cond,
                                   self.applied_seen is not False, self.settings.recording,
                                   with_truth=self.truth_seen is not False)
            if self.last_frf is not None:
                self.frf(self.last_frf)
        except Exception as exc:  # a full or read-only disk must not stop the acquisition
            self._failed("open", exc)
            return
        self.emit("recording_opened", f"recording {path}", "info",
                  {"path": str(path), "run_uid": doc.run_uid}, doc.k)  # the run's tick, not
        # the latest sensor block's (which depends on when the start document came)
        self._held = [ev for ev in self.recent_events if ev.k >= doc.k]  # published with
        # the start document but arrived before it

    def _failed(self, what: str, exc: Exception) -> None:
        self.failures += 1
        log.exception("recording %s failed", what)
        path = self.path
        if self.rec is not None:
            try:
                self.rec.f.close()
            except Exception:
                log.exception("closing %s after a failure", path)
        self.rec = None
        self.emit("recording_failed", f"recording {path or '(none)'}: {what} failed: {exc}",
                  "error", {"path": path})

    def guard(self, what: str, fn: Callable[..., None], *args: Any) -> None:
        """Run one run-file writer call; on an error abandon the recording (reported once)."""
        if self.rec is None:
            return
        try:
            fn(*args)
        except Exception as exc:
            self._failed(what, exc)

    def frf(self, msg: m.FrfMsg) -> None:
        self.last_frf = msg
        if self.rec is None:
            return
        h = msg.h_array()
        self.guard("frf", self.rec.set_frf, msg, h.real, h.imag, msg.cond_array(),
                   msg.coherence_array())

    def flush(self, k_now: int | None = None) -> None:
        """Write the buffers; events only once the sensors are HOLD_TICKS past them (an
        event stamped at or after the stop tick may still arrive before the stop)."""
        if self.rec is None:
            return
        if k_now is not None:
            self._write_events(k_now - HOLD_TICKS)
        self.guard("flush", self.rec.flush)

    def _write_events(self, below_k: int | None) -> None:
        keep = []
        for ev in self._held:
            if below_k is None or ev.k < below_k:
                if self.k_stop is None or ev.k < self.k_stop:
                    self.guard("event", self.rec.add_event, ev)
            else:
                keep.append(ev)
        self._held = keep

    def window(self, k0: int, n_ticks: int) -> tuple[int, int] | None:
        """Rows [a, b) of a block of ticks [k0, k0 + n_ticks) inside the run's window."""
        a = max(0, self.k_start - k0)
        b = n_ticks if self.k_stop is None else min(n_ticks, self.k_stop - k0)
        return (a, b) if a < b else None

    def event(self, ev: m.Event) -> None:
        self.recent_events.append(ev)
        if self.rec is not None and ev.k >= self.k_start:
            self._held.append(ev)

    def finish(self, status: str, reason: str, stop_k: int, now_s: float) -> None:
        """The run's stop document: close once the sensor and drive blocks have reached
        stop_k and GRACE_S has passed (what other topics sent just before the stop may
        arrive just after it), or after close_linger_s."""
        if self.rec is None:
            return
        self.k_stop = stop_k
        self.pending = (status, reason, stop_k, now_s)

    def poll(self, k_sensors: int, k_drive: int, now_s: float) -> None:
        """Close a finished run once its blocks are in (k_*: end of the latest block seen)."""
        if self.pending is None:
            return
        status, reason, stop_k, t_stop = self.pending
        complete = min(k_sensors, k_drive) >= stop_k
        if (complete and now_s >= t_stop + GRACE_S) or \
                now_s >= t_stop + self.settings.recording.close_linger_s:
            if not complete:
                log.warning("run closed before its last blocks arrived (sensors to k=%d, "
                            "drive to k=%d, stop k=%d)", k_sensors, k_drive, stop_k)
            self.close(status, reason, stop_k)

    def close(self, status: str, reason: str, stop_k: int) -> None:
        if self.pending is not None:  # the run had ended: that is how it ended
            status, reason, stop_k, _ = self.pending
            self.pending = None
        if self.rec is not None:
            self._write_events(None)  # cut at the stop tick when a stop document came
        rec, self.rec = self.rec, None
        if rec is None:
            return
        try:
            counters = rec.counters()
            rec.close(status or "stopped", reason, stop_k, wall_time_iso())
        except Exception as exc:
            self.rec = rec
            self._failed("close", exc)
            return
        self.emit("recording_closed", f"recording {rec.path} closed: {status} {reason}".strip(),
                  "info", {"path": str(rec.path), "status": status, **counters})
