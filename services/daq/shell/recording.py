"""Run recording lifecycle: a file opens on a RunDoc "start" and closes on "stop", on a lost
controller, on a new start, or when the DAQ ends (SIGTERM). A disk error never stops the
acquisition: the recording is abandoned, the error reported, accel6 keeps flowing."""

from __future__ import annotations

import datetime as dt
import logging
import re
from collections.abc import Callable
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.daq.shell.recorder import RunMeta, RunRecorder
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m
from microvib.proto.codec import unpack_array

log = logging.getLogger("microvib.daq.recording")


def software_version() -> str:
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
    """Owns the current RunRecorder (if any). Callers hold the service lock."""

    def __init__(self, settings: DaqSettings, info: m.PlantInfo, table: ChannelTable,
                 emit: Callable[[str, str, str, dict[str, Any]], None]) -> None:
        self.settings = settings
        self.info = info
        self.table = table
        self.emit = emit  # (kind, message, severity, data) -> publishes a DAQ event
        self.rec: RunRecorder | None = None
        self.last_frf: m.FrfMsg | None = None
        self.applied_seen: bool | None = None
        self.failures = 0

    @property
    def path(self) -> str:
        return str(self.rec.path) if self.rec is not None else ""

    def open(self, doc: m.RunDoc, matrix_v: np.ndarray, cond: float) -> None:
        if self.rec is not None:
            self.close("superseded", f"new run {doc.run_uid} started", doc.k)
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
            self.rec = RunRecorder(path, meta, self.table, matrix_v, cond,
                                   self.applied_seen is not False, self.settings.recording)
            if self.last_frf is not None:
                self.frf(self.last_frf)
        except Exception as exc:  # a full or read-only disk must not stop the acquisition
            self._failed("open", exc)
            return
        self.emit("recording_opened", f"recording {path}", "info",
                  {"path": str(path), "run_uid": doc.run_uid})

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
        """Run one recorder call; on an error abandon the recording (reported once)."""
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
        n = len(msg.freqs_hz)
        shape = (n, 6, 6)
        coh = unpack_array(msg.coherence, shape, "coherence") if msg.coherence else None
        self.guard("frf", self.rec.set_frf, msg, unpack_array(msg.h_re, shape, "h_re"),
                   unpack_array(msg.h_im, shape, "h_im"), unpack_array(msg.cond, (n,)), coh)

    def flush(self) -> None:
        if self.rec is not None:
            self.guard("flush", self.rec.flush)

    def close(self, status: str, reason: str, stop_k: int) -> None:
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
