"""One HDF5 file per run, written incrementally in SWMR mode (the format: `proto/runfile.py`).

Why SWMR: a file written without it and killed mid-write is marked "open for write" and
may hold half-written metadata; h5py then refuses to open it. In SWMR mode (libver
'latest') HDF5 orders its metadata writes so that the file is always consistent on disk,
and after a SIGKILL `h5py.File(path, "r", swmr=True)` opens it with every dataset as of the
last flush (tests/daq/test_service.py kills a real DAQ process to check this). SWMR forbids
creating objects once it is on, so every dataset is created (empty, chunked, resizable) when
the run starts; the final status goes into /run/status and, after a clean close, also into
the root attributes (the file is reopened without SWMR for that). The verification group
(a simulated plant's true accel6) is created at the start when the plant may send it and
removed at a clean close when no block carried it.

Memory is bounded: each stream holds at most `buffer_ticks` rows before writing them out,
tables at most 256 rows; `flush()` (called at least every flush_interval_s of wall time)
writes the buffers and flushes the file.
"""

from __future__ import annotations

import functools
import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import h5py
import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.ticks import TickTracker
from microvib.daq.shell.settings import RecordingSettings
from microvib.proto import messages as m
from microvib.proto import runfile as rf
from microvib.proto import sweepfile

log = logging.getLogger("microvib.daq.runfile_writer")
TABLE_BUFFER = 256
T = TypeVar("T")


def _or_zeros(values: np.ndarray | None, table: ChannelTable) -> np.ndarray:
    return values if values is not None else np.zeros(table.n_channels)


@dataclass(frozen=True)
class RunMeta:
    """What a run file says about itself (root attributes)."""

    run_uid: str
    test_name: str
    start_k: int
    start_wall_time: str
    rig: str
    software_version: str
    spec_json: str = ""
    rig_toml: str = ""
    plant_kind: str = ""
    plant_software_version: str = ""
    lines_hz: tuple[float, ...] = ()
    metadata: dict[str, Any] = field(default_factory=dict)
    seeds: dict[str, Any] = field(default_factory=dict)
    session: int = 0  # the controller session whose ticks the file holds


def _resizable(g: h5py.Group, name: str, width: tuple[int, ...], dtype: Any, chunk: int,
               units: str, **kw: Any) -> h5py.Dataset:
    ds = g.create_dataset(name, shape=(0, *width), maxshape=(None, *width),
                          chunks=(chunk, *width), dtype=dtype, **kw)
    ds.attrs["units"] = units
    return ds


class _Shared:
    """What a file's streams and tables share.

    bytes: taken since the file's last flush, buffered or in HDF5's cache, what the next
    flush may put on disk; a running count, as the space check asks on every block (summing
    the streams and tables each time had cost ~80 us per block).
    io: held by every HDF5 call on the file. The service lock guards the buffers; a flush
    staged under it (`RunFileWriter.stage`) is written under `io` alone, so the sensor path
    goes on meanwhile and waits only if it has to write too.
    flushes: how many flushes the file had (a stage is accounted only if none came since)."""

    __slots__ = ("bytes", "flushes", "io")

    def __init__(self) -> None:
        self.bytes = 0
        self.io = threading.RLock()
        self.flushes = 0


@dataclass
class Staged:
    """Rows and table entries taken off their buffers for a flush (RunFileWriter.stage)."""

    rows: list[tuple[_Rows, np.ndarray, np.ndarray]]
    tables: list[tuple[_Table, list[tuple[Any, ...]]]]
    bytes: int  # the pending bytes they account for
    flushes: int  # the file's flushes when they were staged


class _Rows:
    """A sample stream: data (n, width) plus tick index k (n,), with a block table."""

    def __init__(self, g: h5py.Group, name: str, width: int, units: str, columns: str,
                 block_dtype: np.dtype, s: RecordingSettings, shared: _Shared) -> None:
        comp = {"compression": "gzip", "compression_opts": 1} if s.compression == "gzip" \
            else {}
        # By default the samples have no chunk cache (h5py takes 0 for "HDF5's default", so
        # 1 byte): whole chunks go straight to the file; a cache only added a copy of every
        # row and a flush that wrote them all again under the DAQ's lock. The tick index
        # keeps HDF5's cache: a compressed chunk rewritten at every flush without one costs
        # a decompression and a compression (measured: 0.67 ms instead of 0.19 per write).
        self.data = _resizable(g, name, (width,), "<f8", s.chunk_ticks, units, **comp,
                               rdcc_nbytes=max(1, s.chunk_cache_bytes))
        self.data.attrs["columns"] = columns
        self.k = _resizable(g, "k", (), "<i8", s.chunk_ticks, "tick", fillvalue=-1,
                            shuffle=True, compression="gzip", compression_opts=1)
        self.k.attrs["tick_rate_hz"] = m.TICK_RATE_HZ
        self.blocks = _Table(g, "blocks", block_dtype, "1", shared)
        # what a new chunk of the stream takes (data and tick index), bytes: kept here, as
        # h5py's properties cost ~10 us each and the space check runs on every block
        self.chunk_bytes = s.chunk_ticks * (width + 1) * 8
        self._chunk = s.chunk_ticks
        # two buffers each: the rows of a staged flush stay in one while the other fills
        self._bufs = [np.empty((s.buffer_ticks, width)) for _ in range(2)]
        self._kbufs = [np.empty(s.buffer_ticks, np.int64) for _ in range(2)]
        self._buf, self._kbuf = self._bufs[0], self._kbufs[0]
        self._n = 0
        self.rows = 0  # rows taken (written or buffered)
        self._row_bytes = (width + 1) * 8  # data and tick index
        self._shared = shared
        self.tracker = TickTracker()

    def append(self, k0: int, x: np.ndarray) -> int:
        """Take rows x (B, width) for ticks [k0, k0 + B); return the first row index."""
        row = self.rows
        n = x.shape[0]
        if self._n + n > self._buf.shape[0]:
            self._write_whole_chunks()
        if self._n + n > self._buf.shape[0]:
            self.write()
        if n > self._buf.shape[0]:
            self._write(x, np.arange(k0, k0 + n, dtype=np.int64))
        else:
            self._buf[self._n:self._n + n] = x
            self._kbuf[self._n:self._n + n] = np.arange(k0, k0 + n)
            self._n += n
        self.rows += n
        self._shared.bytes += n * self._row_bytes  # on disk at the file's next flush
        return row

    def _write(self, x: np.ndarray, k: np.ndarray) -> None:
        with self._shared.io:
            n0 = self.data.shape[0]
            n = x.shape[0]
            self.data.resize(n0 + n, axis=0)
            self.data[n0:] = x
            self.k.resize(n0 + n, axis=0)
            self.k[n0:] = k

    def _write_whole_chunks(self) -> None:
        """Write the buffered rows up to the last chunk boundary; keep the rest buffered.
        Whole chunks go to the file without passing through HDF5's chunk cache (by default
        the samples have none), so each row is copied once, not twice."""
        with self._shared.io:
            n0 = self.data.shape[0]
            n = (n0 + self._n) // self._chunk * self._chunk - n0
            if n <= 0:
                return
            self._write(self._buf[:n], self._kbuf[:n])
        rest = self._n - n
        self._buf[:rest] = self._buf[n:self._n]  # numpy copies overlapping slices safely
        self._kbuf[:rest] = self._kbuf[n:self._n]
        self._n = rest

    def write(self) -> None:
        if self._n:
            self._write(self._buf[:self._n], self._kbuf[:self._n])
            self._n = 0
        self.blocks.write()

    def stage(self) -> tuple[np.ndarray, np.ndarray]:
        """The buffered rows (data, k), taken off: the other buffer fills meanwhile. They
        stay valid until the next stage (the caller writes them before that)."""
        x, k = self._buf[:self._n], self._kbuf[:self._n]
        spare = 1 if self._buf is self._bufs[0] else 0
        self._buf, self._kbuf, self._n = self._bufs[spare], self._kbufs[spare], 0
        return x, k

    def discard(self) -> None:
        """Drop the rows not written yet (a recording stopped for lack of space)."""
        self._shared.bytes -= self._n * self._row_bytes
        self._n = 0
        self.blocks.discard()

    def datasets(self) -> list[h5py.Dataset]:
        return [self.data, self.k, self.blocks.ds]

    def cut(self, stop_k: int) -> int:
        """Drop the rows at ticks >= stop_k (written or buffered) and trim the block table
        to match; return how many blocks remain. A block past the stop can arrive before the
        stop document (the streams and the document come on different threads). The caller
        holds the file's io lock."""
        self.write()
        blocks = self.blocks.ds[()]  # one row per block: small
        if not len(blocks):
            return 0
        end = blocks["k0"] + blocks["n_ticks"]
        if end[-1] <= stop_k:
            return len(blocks)
        first = end - blocks["n_rows"]  # ascending: the tracker admits ticks in order
        kept = int(np.searchsorted(first, stop_k))
        if kept:
            last = blocks[kept - 1]
            over = int(end[kept - 1]) - stop_k
            if over > 0:
                last["n_ticks"] -= over
                last["n_rows"] -= over
            n_rows = int(last["row"]) + int(last["n_rows"])
        else:
            n_rows = int(blocks[0]["row"])
        for ds in (self.data, self.k):
            ds.resize(n_rows, axis=0)
        self.blocks.ds.resize(kept, axis=0)
        if kept:
            self.blocks.ds[kept - 1] = last
        self.rows = n_rows
        return kept


class _Table:
    """A resizable compound dataset with a small row buffer."""

    def __init__(self, g: h5py.Group, name: str, dtype: np.dtype, units: str,
                 shared: _Shared, chunk: int = 256) -> None:
        self.ds = _resizable(g, name, (), dtype, chunk, units)
        self._itemsize = np.dtype(dtype).itemsize
        self._rows: list[tuple[Any, ...]] = []
        self._shared = shared

    def add(self, row: tuple[Any, ...]) -> None:
        self._rows.append(row)
        self._shared.bytes += self._itemsize
        if len(self._rows) >= TABLE_BUFFER:
            self.write()

    def write(self) -> None:
        if self._rows:
            self.write_rows(self._rows)
            self._rows.clear()

    def write_rows(self, rows: list[tuple[Any, ...]]) -> None:
        if rows:
            with self._shared.io:
                n0 = self.ds.shape[0]
                self.ds.resize(n0 + len(rows), axis=0)
                self.ds[n0:] = np.array(rows, dtype=self.ds.dtype)

    def stage(self) -> list[tuple[Any, ...]]:
        """The buffered rows, taken off (a new list fills meanwhile)."""
        rows, self._rows = self._rows, []
        return rows

    def discard(self) -> None:
        self._shared.bytes -= len(self._rows) * self._itemsize
        self._rows.clear()

    def keep(self, n: int) -> None:
        """Keep the first n rows (after writing the buffered ones)."""
        self.write()
        with self._shared.io:
            if self.ds.shape[0] > n:
                self.ds.resize(n, axis=0)


def _holding_io(method: Callable[..., T]) -> Callable[..., T]:
    """A RunFileWriter method that calls HDF5: it holds the file's io lock."""
    @functools.wraps(method)
    def held(self: RunFileWriter, *args: Any, **kwargs: Any) -> T:
        with self._shared.io:
            return method(self, *args, **kwargs)
    return held


def _json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


class RunFileWriter:
    """Writes one run. Not thread-safe: the service serialises calls with its lock."""

    def __init__(self, path: Path, meta: RunMeta, table: ChannelTable, matrix_v: np.ndarray,
                 cond: float, with_applied: bool, settings: RecordingSettings, *,
                 with_truth: bool = False) -> None:
        self.path = path
        self.meta = meta
        self.closed = False  # stop() or close() was called (later calls are no-ops)
        self.released = False  # ... and HDF5 closed the file (not after a failed flush)
        self.f = h5py.File(path, "w", libver="latest")
        self._write_meta(meta)
        self._write_channels(table, matrix_v, cond)
        s = settings
        c = table.n_channels
        self._shared = p = _Shared()
        self.sensors = _Rows(self.f.create_group("sensors"), "volts", c, "V",
                             ",".join(table.names), rf.SENSOR_BLOCK, s, p)
        self._applied_buf: _Rows | None = None
        if with_applied:
            self._applied_buf = _Rows(self.f.create_group("applied"), "force_n", 6,
                                      "N", rf.LEG_COLUMNS, rf.SENSOR_BLOCK, s, p)
        self.accel6 = _Rows(self.f.create_group("accel6"), "accel", 6, rf.ACCEL_UNITS,
                            rf.ACCEL_COLUMNS, rf.ACCEL_BLOCK, s, p)
        self._truth: _Rows | None = None
        self.truth_rows = 0  # rows that carried truth (not NaN)
        if with_truth:
            g = self.f.create_group(rf.TRUTH_GROUP)
            g.attrs["description"] = rf.TRUTH_DESCRIPTION
            self._truth = _Rows(g, rf.TRUTH_NAME, 6, rf.ACCEL_UNITS, rf.ACCEL_COLUMNS,
                                rf.SENSOR_BLOCK, s, p)
            self._truth.data.attrs["description"] = rf.TRUTH_DESCRIPTION
        self._excluded = _Table(self.f["accel6"], "excluded",
                                np.dtype([("excluded", np.bool_, (c,))]), "1", p)
        self.drive = _Rows(self.f.create_group("drive"), "force_n", 6, "N", rf.LEG_COLUMNS,
                           rf.DRIVE_BLOCK, s, p)
        self.gaps = _Table(self.f, "gaps", rf.GAP, "tick", p)
        self.events = _Table(self.f, "events", rf.EVENT, "1", p)
        self.results = _Table(self.f, "results", rf.RESULT, "SI (m/s^2, rad/s^2), %, rad", p)
        # a new chunk of every stream (HDF5 allocates chunks whole) and 64 kB of metadata
        self._flush_overhead = sum(r.chunk_bytes for r in self._streams()) + 65536
        self._create_frf()
        # a sweep's profile, one dataset per pass, made now: SWMR mode allows no new ones
        self._sweep = sweepfile.layout(meta.spec_json)
        self._sweep_sets = sweepfile.create(self.f, self._sweep) if self._sweep else []
        self.f.swmr_mode = True
        self.f.flush()
        self._good = self._lengths()

    # --- creation ------------------------------------------------------------------------

    def _write_meta(self, meta: RunMeta) -> None:
        a = self.f.attrs
        a.update({"format": rf.FORMAT, "format_version": rf.FORMAT_VERSION,
                  "run_uid": meta.run_uid, "test_name": meta.test_name, "rig": meta.rig,
                  "start_k": meta.start_k, "start_wall_time": meta.start_wall_time,
                  "tick_rate_hz": m.TICK_RATE_HZ, "software_version": meta.software_version,
                  "spec_json": meta.spec_json, "rig_toml": meta.rig_toml,
                  "plant_kind": meta.plant_kind,
                  "plant_software_version": meta.plant_software_version,
                  "metadata_json": _json(meta.metadata), "seeds_json": _json(meta.seeds),
                  "lines_hz": np.asarray(meta.lines_hz, dtype=np.float64),
                  "session": np.int64(meta.session)})
        st = self.f.create_group("run").create_dataset("status", shape=(1,), dtype=rf.STATUS)
        st.attrs["units"] = "1"
        st[0] = (b"running", b"", -1, b"")

    def _write_channels(self, table: ChannelTable, matrix_v: np.ndarray, cond: float) -> None:
        g = self.f.create_group("channels")
        for name, data, units in [
            ("name", np.array([n.encode() for n in table.names], dtype="S64"), "1"),
            ("position_m", table.position_m, "m"), ("direction", table.direction, "1"),
            ("sensitivity_v_per_m_s2", table.sensitivity_v_per_m_s2, "V/(m/s^2)"),
            ("range_v", table.range_v, "V"), ("bits", table.bits, "1"),
            ("noise_density_m_s2_rthz", table.noise_density_m_s2_rthz, "(m/s^2)/sqrt(Hz)"),
            ("sensitivity_tol_rel", _or_zeros(table.sensitivity_tol_rel, table), "1"),
            ("alignment_tol_rad", _or_zeros(table.alignment_tol_rad, table), "rad")]:
            g.create_dataset(name, data=data).attrs["units"] = units
        red = self.f.create_group("reduction")
        ds = red.create_dataset("matrix_v", data=matrix_v)
        ds.attrs.update({"units": "(m/s^2 or rad/s^2)/V", "cond": cond,
                         "rows": rf.ACCEL_COLUMNS})

    def _create_frf(self) -> None:
        g = self.f.create_group("frf")
        g.attrs["convention"] = "H[f, i, j] = DOF i (x..rz at O) per N on leg j"
        self._frf = {
            "freqs_hz": _resizable(g, "freqs_hz", (), "<f8", 64, "Hz"),
            "h_re": _resizable(g, "h_re", (6, 6), "<f8", 64, "(m/s^2 or rad/s^2)/N"),
            "h_im": _resizable(g, "h_im", (6, 6), "<f8", 64, "(m/s^2 or rad/s^2)/N"),
            "cond": _resizable(g, "cond", (), "<f8", 64, "1"),
            "coherence": _resizable(g, "coherence", (6, 6), "<f8", 64, "1"),
        }
        info = g.create_dataset("info", shape=(1,), dtype=rf.FRF_INFO)
        info.attrs["units"] = "1"
        info[0] = (b"", b"", 0.0, 0)
        self._frf_info = info

    # --- data ----------------------------------------------------------------------------

    def _admit(self, stream: str, rows: _Rows, k0: int, n: int) -> int:
        adm = rows.tracker.admit(k0, n)
        if adm.gap is not None:
            self.gaps.add((stream.encode(), *adm.gap))
        return adm.skip

    def add_sensors(self, blk: m.SensorBlock, volts: np.ndarray,
                    applied: np.ndarray | None, truth: np.ndarray | None = None) -> None:
        """Rows of a sensor block: volts (B, C) V, applied (B, 6) N and truth (B, 6) SI
        (the plant's true accel6 at O) when the block carried them (else NaN rows)."""
        skip = self._admit("sensors", self.sensors, blk.k0, blk.n_ticks)
        if skip >= blk.n_ticks:
            return
        row = self.sensors.append(blk.k0 + skip, volts[skip:])
        info = (blk.seq, blk.k0, blk.n_ticks, row, blk.n_ticks - skip, blk.saturated_legs & 255,
                blk.endstop_legs & 255, blk.watchdog_tripped, blk.free_running,
                blk.drive_epoch)
        self.sensors.blocks.add(info)
        if self._applied_buf is not None:
            data = applied[skip:] if applied is not None else np.full((blk.n_ticks - skip, 6),
                                                                       np.nan)
            arow = self._applied_buf.append(blk.k0 + skip, data)
            self._applied_buf.blocks.add((*info[:3], arow, *info[4:]))
        if self._truth is not None:
            n = blk.n_ticks - skip
            if truth is not None:
                self.truth_rows += n
            data = truth[skip:] if truth is not None else np.full((n, 6), np.nan)
            trow = self._truth.append(blk.k0 + skip, data)
            self._truth.blocks.add((*info[:3], trow, *info[4:]))

    def add_accel6(self, blk: m.Accel6Block, accel: np.ndarray, excluded_mask: np.ndarray
                   ) -> None:
        skip = self._admit("accel6", self.accel6, blk.k0, blk.n_ticks)
        if skip >= blk.n_ticks:
            return
        row = self.accel6.append(blk.k0 + skip, accel[skip:])
        self.accel6.blocks.add((blk.seq, blk.source_seq, blk.k0, blk.n_ticks, row,
                                blk.n_ticks - skip, blk.valid, blk.cond))
        self._excluded.add((excluded_mask.copy(),))

    def add_drive(self, blk: m.DriveBlock, force: np.ndarray) -> None:
        skip = self._admit("drive", self.drive, blk.k0, blk.n_ticks)
        if skip >= blk.n_ticks:
            return
        row = self.drive.append(blk.k0 + skip, force[skip:])
        self.drive.blocks.add((blk.seq, blk.epoch, blk.k0, blk.n_ticks, row,
                               blk.n_ticks - skip, blk.realtime))

    def add_event(self, ev: m.Event) -> None:
        self.events.add((ev.k, rf.fixed(ev.source, 32), rf.fixed(ev.kind, 64),
                         rf.fixed(ev.severity, 8), rf.fixed(ev.message, 512),
                         rf.fixed(_json(ev.data), 2048)))

    @_holding_io
    def set_frf(self, msg: m.FrfMsg, h_re: np.ndarray, h_im: np.ndarray, cond: np.ndarray,
                coherence: np.ndarray | None) -> None:
        n = len(msg.freqs_hz)
        values = {"freqs_hz": np.asarray(msg.freqs_hz, dtype=np.float64), "h_re": h_re,
                  "h_im": h_im, "cond": cond,
                  "coherence": coherence if coherence is not None
                  else np.full((n, 6, 6), np.nan)}
        for name, ds in self._frf.items():
            ds.resize(n, axis=0)
            ds[:] = values[name]
        count = int(self._frf_info[0]["count"]) + 1
        self._frf_info[0] = (rf.fixed(msg.run_uid, 64), rf.fixed(msg.method, 32),
                             msg.emulated_s, count)

    @_holding_io
    def add_results(self, msg: m.ResultsMsg) -> None:
        if msg.sweep is not None and not msg.sweep.live and self._sweep is not None \
                and 0 <= msg.iteration < len(self._sweep_sets):
            # a pass's complete profile replaces what its dataset held (rewritten whole:
            # once per pass, a few hundred rows)
            rows = sweepfile.pass_rows(msg, self._sweep_sets[msg.iteration].dtype)
            ds = self._sweep_sets[msg.iteration]
            ds.resize(len(rows), axis=0)
            ds[:] = rows
        for r in msg.lines:
            self.results.add((msg.iteration, msg.final, msg.k, rf.fixed(r.axis, 4), r.freq_hz,
                              r.target, r.actual, r.phase_rad, r.error_pct, r.offaxis_pct,
                              rf.fixed(r.status, 12), r.uncertainty, r.window_s, r.window_k0,
                              rf.fixed(r.window_taper, 8)))

    # --- lifecycle -----------------------------------------------------------------------

    def _streams(self) -> list[_Rows]:
        out = [self.sensors, self.accel6, self.drive]
        return out + [r for r in (self._applied_buf, self._truth) if r is not None]

    def _tables(self) -> list[_Table]:
        return [self._excluded, self.gaps, self.events, self.results]

    @_holding_io
    def flush(self) -> None:
        """Write every buffer and flush the file (readable after a crash from here on)."""
        for rows in self._streams():
            rows.write()
        for tab in self._tables():
            tab.write()
        self.f.flush()
        self._good = self._lengths()
        self._shared.bytes = 0
        self._shared.flushes += 1

    @property
    def io(self) -> threading.RLock:
        """The lock every HDF5 call on this file holds."""
        return self._shared.io

    def stage(self) -> Staged:
        """Take every buffered row and table entry off for a flush (the caller holds the
        service lock, and takes `io` before releasing it: nothing is written in between)."""
        rows = [(r, *r.stage()) for r in self._streams()]
        tables = [(t, t.stage()) for t in self._tables() + [r.blocks for r in self._streams()]]
        return Staged(rows, tables, self._shared.bytes, self._shared.flushes)

    def write_staged(self, staged: Staged) -> None:
        """Write a stage and flush the file; the caller holds `io` (not the service lock),
        then calls `flushed(staged)` under the service lock."""
        for rows, x, k in staged.rows:
            if len(x):
                rows._write(x, k)
        for tab, entries in staged.tables:
            tab.write_rows(entries)
        self.f.flush()
        self._good = self._lengths()

    def flushed(self, staged: Staged) -> None:
        """A stage is on the disk: what the next flush may add is what came since (all
        of it, if another flush came in between: that one started the count again)."""
        if self._shared.flushes == staged.flushes:
            self._shared.bytes -= staged.bytes
        self._shared.flushes += 1

    def _lengths(self) -> dict[str, int]:
        sets = [d for r in self._streams() for d in r.datasets()] + \
            [t.ds for t in self._tables()]
        return {d.name: d.shape[0] for d in sets}

    def pending_bytes(self) -> int:
        """What the next flush() may add to the file, bytes: the rows and table entries
        taken since the last flush, a new chunk of every stream and 64 kB of metadata."""
        return self._shared.bytes + self._flush_overhead

    @_holding_io
    def stop(self, reason: str, stop_k: int, wall_time: str) -> None:
        """End a recording that cannot go on (no space, a failed write): the rows not yet
        flushed are dropped, every dataset is cut back to its length at the last good flush
        (a failed write may have grown one whose rows never reached the disk: their tick
        index would read -1), the status says "failed" with the reason, and the file is
        closed. Every later call is a no-op."""
        if self.closed:
            return
        self.closed = True
        # No `finally: close()`: closing a file whose flush failed leaves HDF5's ids half
        # released, and the library crashes later (SIGSEGV at the next file it makes, seen
        # in the chaos suite and in the test suite). On failure the file stays open, and
        # the recording retires this writer.
        for rows in self._streams():
            rows.discard()
        for tab in self._tables():
            tab.discard()
        for name, n in getattr(self, "_good", {}).items():
            ds = self.f[name]
            if ds.shape[0] != n:
                ds.resize(n, axis=0)
        self.f["run/status"][0] = (b"failed", rf.fixed(reason, 256), stop_k,
                                   rf.fixed(wall_time, 32))
        self.f.flush()
        self.f.close()
        self.released = True

    def counters(self) -> dict[str, int]:
        main = (self.sensors, self.accel6, self.drive)
        return {"gaps": sum(r.tracker.gaps for r in main),
                "dropped_ticks": sum(r.tracker.dropped_ticks for r in main),
                "ticks": self.accel6.rows}

    @_holding_io
    def cut(self, stop_k: int) -> None:
        """End every stream at stop_k: the file holds the run's ticks [k_start, stop_k)."""
        for rows in self._streams():
            kept = rows.cut(stop_k)
            if rows is self.accel6:
                self._excluded.keep(kept)  # one row per accel6 block
        self.gaps.write()
        gaps = self.gaps.ds[()]
        inside = gaps["k_start"] < stop_k
        if not inside.all():
            gaps = gaps[inside]
            gaps["k_end"] = np.minimum(gaps["k_end"], stop_k)
            self.gaps.ds.resize(len(gaps), axis=0)
            self.gaps.ds[:] = gaps

    @_holding_io
    def close(self, status: str, reason: str, stop_k: int, wall_time: str,
              cut_k: int | None = None) -> None:
        """Flush, write the final status, close; then stamp the root attributes. cut_k: the
        run's stop tick from its stop document (rows at or past it are dropped first)."""
        if self.closed:
            return
        self.closed = True
        if cut_k is not None:
            self.cut(cut_k)
        self.flush()  # on failure left open, as in stop()
        self.f["run/status"][0] = (rf.fixed(status, 16), rf.fixed(reason, 256), stop_k,
                                   rf.fixed(wall_time, 32))
        self.f.close()
        self.released = True
        with h5py.File(self.path, "a") as f:  # SWMR is off now: attributes may be added
            if self._truth is not None and self.truth_rows == 0:
                del f[rf.TRUTH_GROUP]  # the plant never sent truth (hardware)
            f.attrs.update({"status": status, "reason": reason, "stop_k": stop_k,
                            "stop_wall_time": wall_time, **self.counters()})
