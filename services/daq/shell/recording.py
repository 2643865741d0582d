"""Run recording lifecycle: a file opens on a RunDoc "start" and closes on "stop", on a lost
controller, on a new start, or when the DAQ ends (SIGTERM). A disk error never stops the
acquisition: the recording is abandoned, the error reported, accel6 keeps flowing.

A run's file holds exactly its ticks [start k, stop k): blocks are cut to that window, and
after the stop document the file stays open until the sensor blocks still in flight up to
the stop tick have arrived (at most `close_linger_s` of wall time: a dead plant sends none),
so the same run always records the same data. Events are kept when k_start <= k < k_stop
(one stamped k_stop, like the sequencer's move at the end, belongs with the next run); the
few that arrive just before the start document (another topic) come from a short history.

Storage: a run starts recording only with `min_free_mb` free; before every write the free
space is checked against what the write adds, and a recording that would take the disk below
`min_free_mb` stops cleanly: rows not flushed are dropped, the file (status "failed",
reason "no space left") reads up to its last flush. A write that fails anyway (another
process filled the disk) stops the recording at the first error the same way, after giving
back the reserve file kept beside it, and nothing touches that file again. Either way the
DAQ publishes `recording_failed` with the message "recording failed: <cause>", which the
controller takes as the reason to stop the run."""

from __future__ import annotations

import datetime as dt
import errno
import functools
import logging
import os
import re
import shutil
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.daq.shell.runfile_writer import RunFileWriter, RunMeta, Staged
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m

log = logging.getLogger("microvib.daq.recording")
GRACE_S = 0.2  # wall s a finished run stays open for stragglers on other topics
HOLD_TICKS = 5000  # events are written once the sensor stream is 1 s (emulated) past them
NO_SPACE = "no space left"
DATA_CALLS = frozenset({"sensors", "accel6", "drive", "flush", "results", "frf"})
HEADROOM_TTL_S = 0.1  # the disk's free space is asked at most this often (s)
# Writers whose stop failed, for the process's life: not the recording's, which may itself
# be freed (a test's service; a DAQ re-made), and freeing them would call into HDF5.
RETIRED: list[RunFileWriter] = []
# A block this far beyond the latest one of the run (10 min emulated) is no tick of it.
PLAUSIBLE_AHEAD_TICKS = 600 * m.TICK_RATE_HZ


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


def _release(reserve: Path | None) -> None:
    """Give a recording's reserve file back to the disk."""
    if reserve is not None:
        try:
            reserve.unlink()
        except OSError:
            log.warning("could not remove %s", reserve)


@dataclass
class Closing:
    """A recording taken off for closing (Recording.detach), with how it ended."""

    rec: RunFileWriter
    reserve: Path | None
    status: str
    reason: str
    stop_k: int
    cut_k: int | None = None  # the stop document's tick: nothing at or past it is kept


@dataclass
class StagedFlush:
    """A flush staged under the service lock (Recording.stage_flush), the file's io lock
    held until it is written."""

    rec: RunFileWriter
    staged: Staged


@dataclass
class Prepared:
    """A run's file made ahead of `Recording.open` (or why not: short of space, an error)."""

    rec: RunFileWriter | None = None
    reserve: Path | None = None
    short: str = ""
    error: Exception | None = None


class Recording:
    """Owns the current RunFileWriter (if any). Callers hold the service lock (but for
    `prepare`)."""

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
        self.retired = RETIRED  # writers whose stop failed (see _stop)
        self._reserve: Path | None = None
        self.k_start = 0
        self.k_stop: int | None = None
        self.session = 0  # the run's controller session (0: unknown, any block's)
        self.k_last = 0   # end of the latest block taken into the run
        self.refused = 0  # blocks of another session or implausibly far ahead
        self.pending: tuple[str, str, int, float] | None = None  # status, reason, k, t_stop
        self.recent_events: deque[m.Event] = deque(maxlen=64)
        self._held: list[m.Event] = []  # events of this run not written yet
        # (when, headroom, the writer's pending bytes then): the last answer of the disk
        self._room_asked: tuple[float, int, int] | None = None
        software_version()  # looked up now, not at the start of the first run

    @property
    def path(self) -> str:
        return str(self.rec.path) if self.rec is not None else ""

    def prepare(self, doc: m.RunDoc, matrix_v: np.ndarray, cond: float) -> Prepared:
        """Create the run's file (the slow part of opening: tens of datasets, the reserve,
        the first flush; 100-300 ms on a loaded host). Touches no state of the recording,
        so a realtime DAQ calls it outside its lock and the sensor path goes on meanwhile;
        `open()` installs the result. A failure is returned, reported by `open()`."""
        if not self.settings.recording.enabled:
            return Prepared()
        start = wall_time_iso()
        seeds: dict[str, Any] = {"plant_seed": self.info.seed}
        doc_seeds = doc.metadata.get("seeds")
        if isinstance(doc_seeds, dict):
            seeds.update(doc_seeds)
        meta = RunMeta(run_uid=doc.run_uid, test_name=doc.test_name, start_k=doc.k,
                       start_wall_time=start, rig=self.info.rig,
                       software_version=software_version(), spec_json=doc.spec_json,
                       rig_toml=self.info.rig_toml, plant_kind=self.info.kind,
                       plant_software_version=self.info.software_version,
                       lines_hz=lines_from(doc), metadata=dict(doc.metadata), seeds=seeds,
                       session=doc.session)
        directory = Path(self.settings.recordings_dir)
        out = Prepared()
        try:
            directory.mkdir(parents=True, exist_ok=True)
            short = self.space_short(self._mb(self.settings.recording.reserve_mb))
            if short:
                out.short = short
                return out
            path = directory / run_file_name(start, doc.test_name, doc.run_uid)
            n = 1
            while path.exists():
                n += 1
                path = path.with_name(f"{path.stem.rsplit('~', 1)[0]}~{n}.h5")
            out.reserve = self._make_reserve(path)
            out.rec = RunFileWriter(path, meta, self.table, matrix_v, cond,
                                    self.applied_seen is not False, self.settings.recording,
                                    with_truth=self.truth_seen is not False)
        except Exception as exc:  # a full or read-only disk must not stop the acquisition
            out.error = exc
        return out

    def open(self, doc: m.RunDoc, matrix_v: np.ndarray, cond: float,
             prepared: Prepared | None = None) -> None:
        """The run starts recording: its file (made now, or by `prepare` beforehand)."""
        if self.rec is not None:
            self.close("superseded", f"new run {doc.run_uid} started", doc.k)
        self.k_start, self.k_stop = doc.k, None
        self.session, self.k_last, self.refused = doc.session, doc.k, 0
        if not self.settings.recording.enabled:
            return
        ready = prepared if prepared is not None else self.prepare(doc, matrix_v, cond)
        if ready.short:
            self._report(NO_SPACE, ready.short, "")
            return
        if ready.error is not None or ready.rec is None:
            self._reserve = ready.reserve
            self._failed("open", ready.error or OSError("no file"))
            return
        self.rec, self._reserve = ready.rec, ready.reserve
        path = ready.rec.path
        try:
            if self.last_frf is not None:
                self.frf(self.last_frf)
        except Exception as exc:
            self._failed("open", exc)
            return
        self.emit("recording_opened", f"recording {path}", "info",
                  {"path": str(path), "run_uid": doc.run_uid}, doc.k)  # the run's tick, not
        # the latest sensor block's (which depends on when the start document came)
        self._held = [ev for ev in self.recent_events if ev.k >= doc.k]  # published with
        # the start document but arrived before it

    # --- storage ---------------------------------------------------------------------------

    @staticmethod
    def _mb(mb: float) -> int:
        return round(mb * 1024 * 1024)

    def headroom(self) -> int:
        """Bytes the recordings folder can take before it is down to min_free_mb (< 0:
        below it already; -1 when it cannot be asked)."""
        try:
            free = shutil.disk_usage(self.settings.recordings_dir).free
        except OSError:
            return -1
        return free - self._mb(self.settings.recording.min_free_mb)

    def _room(self, need: int) -> int:
        """The headroom now, bytes, for a writer with `need` pending bytes: the disk is
        asked at most every HEADROOM_TTL_S and after every flush (statvfs on every block
        was a tenth of the DAQ's CPU); in between, the last answer less what this
        recording may have put on disk since (the growth of its pending bytes). A disk
        that others fill meanwhile is caught at the next answer, or by the failed write."""
        now = time.monotonic()
        asked = self._room_asked
        if asked is None or now - asked[0] > HEADROOM_TTL_S or need < asked[2]:
            asked = self._room_asked = (now, self.headroom(), need)
        return asked[1] - max(0, need - asked[2])

    def space_short(self, extra_bytes: int = 0) -> str:
        """'' when the recordings folder keeps min_free_mb after writing extra_bytes, else
        what is missing."""
        room = self.headroom()
        if room >= extra_bytes:
            return ""
        return (f"{self.settings.recordings_dir}: {(room - extra_bytes) / -1e6:.2f} MB short "
                f"of keeping {self.settings.recording.min_free_mb:g} MB free")

    def _make_reserve(self, path: Path) -> Path | None:
        """A file of reserve_mb beside the recording, given back when a write fails."""
        size = self._mb(self.settings.recording.reserve_mb)
        if size <= 0:
            return None
        reserve = path.with_name(f".{path.name}.reserve")
        with open(reserve, "wb") as fh:
            os.posix_fallocate(fh.fileno(), 0, size)
        return reserve

    def _drop_reserve(self) -> None:
        reserve, self._reserve = self._reserve, None
        _release(reserve)

    def _report(self, cause: str, detail: str, path: str) -> None:
        self.failures += 1
        self.emit("recording_failed", f"recording failed: {cause}", "error",
                  {"path": path, "cause": cause, "detail": detail})

    def _stop(self, cause: str, detail: str) -> None:
        """End the current recording at its last good flush (recorder.stop), once."""
        rec, self.rec, self.pending = self.rec, None, None
        self._drop_reserve()  # room for the cut-back and the status
        path = str(rec.path) if rec is not None else ""
        if rec is not None:
            try:
                rec.stop(f"recording failed: {cause}", self.k_last, wall_time_iso())
                if not rec.released:  # a close() whose flush failed came first
                    self._retire(rec)
            except Exception:
                # Nothing more is written to it: the file stays as of its last flush. Its
                # HDF5 objects are left half closed ("Can't decrement id ref count"), and
                # freeing them calls into HDF5 again: the chaos suite saw the DAQ die that
                # way (a full disk, the reserve too small for the final flush). A writer
                # whose stop failed is kept, never touched again, for the process's life.
                log.exception("stopping %s after a failure", path)
                self._retire(rec)
        log.error("recording %s stopped: %s (%s)", path or "(none)", cause, detail)
        self._report(cause, detail, path)

    def _retire(self, rec: RunFileWriter) -> None:
        """Keep a writer whose final flush failed for the process's life, its file open:
        HDF5 cannot close it safely (a half-failed close crashed the library later), and
        while it is open HDF5 never takes a later file for it (HDF5 knows open files by
        device and inode: with the descriptor closed, a new file on the inode was opened
        as the old one). Its space is released when the DAQ restarts."""
        self.retired.append(rec)
        log.error("%s stays open until the DAQ restarts (its final flush failed)", rec.path)

    def _failed(self, what: str, exc: Exception) -> None:
        log.error("recording %s failed: %s", what, exc)
        no_space = (isinstance(exc, OSError) and exc.errno == errno.ENOSPC) or \
            "No space left" in str(exc)
        self._stop(NO_SPACE if no_space else f"{what} failed", str(exc))

    def guard(self, what: str, fn: Callable[..., None], *args: Any) -> None:
        """Run one run-file writer call; stop the recording before a write that would leave
        less than min_free_mb, and at the first error (reported once)."""
        rec = self.rec
        if rec is None:
            return
        if what in DATA_CALLS:
            need = rec.pending_bytes()
            room = self._room(need)
            if need > room:
                self._stop(NO_SPACE, self.space_short(need))
                return
            if what != "flush" and need > room // 4:
                # A filling disk: flush early and often, so that what is on it when the
                # recording has to stop is as recent as can be.
                self.guard("flush", rec.flush)
                if self.rec is None:
                    return
        try:
            fn(*args)
        except Exception as exc:
            self._failed(what, exc)
        if what == "flush":
            self._room_asked = None  # what was pending is on the disk now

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
        if self.rec is not None:
            self.guard("flush", self.rec.flush)

    def stage_flush(self, k_now: int) -> StagedFlush | None:
        """The service-lock half of a flush (`flush`, with the HDF5 writes left for
        `write_staged`, outside the lock). Returns with the file's io lock held, so that
        nothing is written before the stage; None: nothing to write, or the recording
        stopped (no space)."""
        if self.rec is None:
            return None
        self._write_events(k_now - HOLD_TICKS)
        rec = self.rec
        if rec is None:
            return None
        need = rec.pending_bytes()
        if need > self._room(need):
            self._stop(NO_SPACE, self.space_short(need))
            return None
        staged = rec.stage()
        rec.io.acquire()  # free: only write_staged holds it without the service lock
        return StagedFlush(rec, staged)

    def write_staged(self, st: StagedFlush, lock: threading.RLock) -> None:
        """Write a staged flush (the caller does not hold `lock`, the service lock) and
        release the file's io lock; a failure stops the recording, as in `guard`."""
        error: Exception | None = None
        try:
            st.rec.write_staged(st.staged)
        except Exception as exc:
            error = exc
        finally:
            st.rec.io.release()
        with lock:
            if self.rec is not st.rec:  # stopped or closed meanwhile: that reported it
                return
            if error is not None:
                self._failed("flush", error)
                return
            st.rec.flushed(st.staged)
            self._room_asked = None  # what was pending is on the disk now

    def _write_events(self, below_k: int | None) -> None:
        keep = []
        for ev in self._held:
            if below_k is None or ev.k < below_k:
                if self.k_stop is None or ev.k < self.k_stop:
                    assert self.rec is not None  # both callers write only with a file open
                    self.guard("event", self.rec.add_event, ev)
            else:
                keep.append(ev)
        self._held = keep

    def window(self, k0: int, n_ticks: int, session: int = 0) -> tuple[int, int] | None:
        """Rows [a, b) of a block of ticks [k0, k0 + n_ticks) inside the run's window, or
        None. Only the run's controller session counts (a predecessor's blocks, their ticks
        from another clock, never enter the file), and only within PLAUSIBLE_AHEAD_TICKS
        of the latest block taken (a forged k0 far ahead would end the stream)."""
        if self.session and session != self.session:
            self.refused += 1
            return None
        if k0 - self.k_last > PLAUSIBLE_AHEAD_TICKS:
            self.refused += 1
            if self.refused == 1:
                log.warning("block k0=%d is %d ticks ahead of the run (at %d): refused", k0,
                            k0 - self.k_last, self.k_last)
            return None
        a = max(0, self.k_start - k0)
        b = n_ticks if self.k_stop is None else min(n_ticks, self.k_stop - k0)
        if a >= b:
            return None
        self.k_last = max(self.k_last, k0 + b)
        return a, b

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
        closing = self.detach_finished(k_sensors, k_drive, now_s)
        if closing is not None:
            self.finish_close(closing)

    def detach_finished(self, k_sensors: int, k_drive: int, now_s: float) -> Closing | None:
        """`poll`'s first half (under the service lock): a finished run whose blocks are in
        is detached, for `finish_close` outside the lock (a run's close, the file reopened
        to stamp its status, held the lock ~10 ms at the end of every realtime run)."""
        if self.pending is None:
            return None
        status, reason, stop_k, t_stop = self.pending
        complete = min(k_sensors, k_drive) >= stop_k
        if (complete and now_s >= t_stop + GRACE_S) or \
                now_s >= t_stop + self.settings.recording.close_linger_s:
            if not complete:
                log.warning("run closed before its last blocks arrived (sensors to k=%d, "
                            "drive to k=%d, stop k=%d)", k_sensors, k_drive, stop_k)
            return self.detach(status, reason, stop_k)
        return None

    def close(self, status: str, reason: str, stop_k: int) -> None:
        closing = self.detach(status, reason, stop_k)
        if closing is not None:
            self.finish_close(closing)

    def detach(self, status: str, reason: str, stop_k: int) -> Closing | None:
        """The recording state half of close (under the service lock): its events written,
        the writer and its reserve taken from the recording (None: nothing open)."""
        if self.pending is not None:  # the run had ended: that is how it ended
            status, reason, stop_k, _ = self.pending
            self.pending = None
        if self.rec is not None:
            self._write_events(None)  # cut at the stop tick when a stop document came
        rec, self.rec = self.rec, None
        if rec is None:
            return None
        reserve, self._reserve = self._reserve, None
        return Closing(rec, reserve, status, reason, stop_k, self.k_stop)

    def finish_close(self, c: Closing) -> None:
        """The HDF5 half of close: touches no recording state, so a realtime DAQ runs it
        outside its lock (a close is tens of ms: the file reopened to stamp its status)."""
        rec = c.rec
        try:
            short = self.space_short(rec.pending_bytes())
            if short:
                raise OSError(errno.ENOSPC, f"No space left: {short}")
            rec.close(c.status or "stopped", c.reason, c.stop_k, wall_time_iso(), c.cut_k)
            counters = rec.counters()  # after the cut at the stop
        except Exception as exc:
            _release(c.reserve)  # room for the cut-back and the status
            no_space = (isinstance(exc, OSError) and exc.errno == errno.ENOSPC) or \
                "No space left" in str(exc)
            cause = NO_SPACE if no_space else "close failed"
            try:
                rec.stop(f"recording failed: {cause}", c.stop_k, wall_time_iso())
            except Exception:
                log.exception("stopping %s after a failure", rec.path)
            if not rec.released:
                self._retire(rec)
            log.error("recording %s stopped: %s (%s)", rec.path, cause, exc)
            self._report(cause, str(exc), str(rec.path))
            return
        _release(c.reserve)
        self.emit("recording_closed", f"recording {rec.path} closed: {c.status} "
                  f"{c.reason}".strip(), "info",
                  {"path": str(rec.path), "status": c.status, **counters})
