"""The DAQ process: Zenoh wiring around the pipeline, the UI products and the run file
writer.

Hot path (zenoh callback of plant/sensors): decode -> health scan + reduction -> publish
accel6 (same k0 and n_ticks, source_seq = the sensor block's seq) -> ring + run file. The
other callbacks (drive, run documents, FRF, results, events) only record or reconfigure.
The main thread calls `tick()` a few times per second (lines, spectrum, stream, status,
flush). One lock serialises everything that touches shared state; computing the UI
products happens outside it on a copy.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Any

import msgspec
import numpy as np
import zenoh

from microvib.daq.core.channels import ChannelTable, ChannelTableError
from microvib.daq.core.events import HealthEvents
from microvib.daq.core.pipeline import Accel6Pipeline, BlockReport
from microvib.daq.core.reduction import SpanError, calibration_budget
from microvib.daq.core.ring import TickRing
from microvib.daq.core.ticks import TickTracker
from microvib.daq.shell.products import Products
from microvib.daq.shell.recording import Recording, lines_from
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.estimation import CalibrationBudget
from microvib.proto.loopstats import BlockLoopStats
from microvib.proto.transport import Link, fetch_plant_info_from

log = logging.getLogger("microvib.daq")
# Blocks kept for a late start document: at least 64 and at least 1 s of ticks (a realtime
# DAQ makes a run's file outside its lock, up to ~0.3 s, while the blocks go on).
HISTORY_BLOCKS, HISTORY_TICKS = 64, m.TICK_RATE_HZ


class History(deque[Any]):
    """The latest blocks (objects with n_ticks, or tuples whose first item has), at least
    HISTORY_BLOCKS of them and at least HISTORY_TICKS of ticks."""

    def __init__(self) -> None:
        super().__init__()
        self.ticks = 0

    @staticmethod
    def _n(item: Any) -> int:
        return int((item[0] if isinstance(item, tuple) else item).n_ticks)

    def append(self, item: Any) -> None:
        super().append(item)
        self.ticks += self._n(item)
        while len(self) > HISTORY_BLOCKS and self.ticks - self._n(self[0]) >= HISTORY_TICKS:
            self.ticks -= self._n(self.popleft())


class SensorHandoff:
    """Sensor blocks that arrive before the DAQ knows its channel table (it waits for
    plant/info): kept, bounded, and handed to the service in order once it is ready.

    The DAQ subscribes to plant/sensors before it declares its liveliness token, so a
    controller that brings its I/O up on that token never has its first block dropped.
    Bounded in ticks (5 s emulated by default: a realtime controller sends 1 ms blocks
    while the plant's description is on its way); beyond that the oldest go, counted."""

    def __init__(self, link: Link, max_ticks: int = 5 * m.TICK_RATE_HZ) -> None:
        self._lock = threading.Lock()
        self._early: deque[m.SensorBlock] = deque()
        self._ticks = 0
        self.max_ticks = max_ticks
        self._target: Any = None
        self.dropped = 0
        self.subscriber = link.subscribe(link.keys.sensors, Codec(m.SensorBlock), self.put)

    def put(self, blk: m.SensorBlock) -> None:
        with self._lock:
            if self._target is None:
                self._early.append(blk)
                self._ticks += blk.n_ticks
                while self._ticks > self.max_ticks and len(self._early) > 1:
                    self._ticks -= self._early.popleft().n_ticks
                    self.dropped += 1
                return
            target = self._target
        target(blk)

    def connect(self, target: Any) -> None:
        """From now on blocks go to `target`; the early ones first, in arrival order."""
        with self._lock:
            while self._early:
                target(self._early.popleft())
            self._ticks = 0
            self._target = target


class DaqService:
    """Built from an open Link and the plant's description; `start()` subscribes."""

    def __init__(self, link: Link, settings: DaqSettings, info: m.PlantInfo,
                 plant_session: str = "") -> None:
        self.link = link
        self.settings = settings
        self.info = info
        # The plant session the table describes ("" unknown: every block is reduced), and
        # every session seen: another one's blocks are not reduced (proto: SensorBlock).
        self.plant_session = plant_session
        self._plant_sessions = {plant_session} if plant_session else set()
        self.other_plant_blocks = 0
        self.loop = BlockLoopStats()  # the sensor handler's statistics, in daq/status
        self._drive_realtime = False  # the latest drive block's pacing (for lateness)
        self.table = ChannelTable.from_channels(info.channels)
        self.pipe = Accel6Pipeline(self.table, settings.health, settings.cond_max)
        self._budget_of: object = None
        self._budget_q: CalibrationBudget | None = None
        # Compile (or load) the kernels on a throwaway pipeline, for read-only volts as
        # messages give them: the first block must not pay for it.
        read_only = np.zeros((2, self.table.n_channels))
        read_only.flags.writeable = False
        Accel6Pipeline(self.table, settings.health, settings.cond_max).process(0, read_only)
        self.ring = TickRing(round(settings.ring_s * m.TICK_RATE_HZ))
        self.products = Products(settings)
        # Every recorder (HDF5) call happens under this lock, re-entrant because an event
        # emitted while it is held is recorded too.
        self.lock = threading.RLock()
        self.recording = Recording(settings, info, self.table, self._emit)
        self.tracker = TickTracker()
        self.accel_seq = 0
        self.k_now = 0
        self._excluded_list: list[int] = []
        self._mask = np.zeros(self.table.n_channels, dtype=bool)
        self.health_events = HealthEvents(list(self.table.names))
        self._codec: Codec[Any] = Codec(object)
        keys = link.keys
        self._pub_accel = link.publisher(keys.accel6, express=True)
        self._pubs = {name: link.publisher(getattr(keys, f"daq_{name}"))
                      for name in ("lines", "spectrum", "stream", "status")}
        self._pub_events = link.publisher(keys.events("daq"))
        self._subs: list[Any] = []
        self._next_flush = 0.0
        # The last blocks, for a run whose start document arrives after some of its blocks
        # (topics from different publishers are not ordered with each other).
        self._history = History()  # (SensorBlock, Accel6Block)
        self._drive_history = History()  # DriveBlock
        self._drive_end = 0
        self._session = self._drive_session = 0  # controller sessions of the latest blocks
        self._next_ui = 0.0
        self._plant_gone = False
        self._refused: str | None = None  # why the latest plant's channels were refused
        self._stop = threading.Event()

    # --- wiring --------------------------------------------------------------------------

    def start(self, handoff: SensorHandoff | None = None) -> None:
        """Subscribe (the sensor subscription may exist already: `handoff`, its early
        blocks are processed first)."""
        keys, link = self.link.keys, self.link
        handoff = handoff or SensorHandoff(link)
        self._subs = [
            handoff.subscriber,
            link.subscribe(keys.drive, Codec(m.DriveBlock), self.on_drive),
            # In the order the controller put them: the FRF and the events of a run reach
            # its file before the document that ends it (and before the next run starts).
            link.subscribe(keys.controller_run, Codec(m.RunDoc), self.on_run, in_order=True),
            link.subscribe(keys.controller_frf, Codec(m.FrfMsg), self.on_frf, in_order=True),
            link.subscribe(keys.controller_results, Codec(m.ResultsMsg), self.on_results,
                           in_order=True),
            link.subscribe(keys.events("*"), Codec(m.Event), self.on_event, in_order=True),
            link.watch_presence(keys.alive("controller"), self._on_presence, in_order=True),
            link.watch_presence(keys.alive("plant"), self._on_plant_presence),
        ]
        handoff.connect(self.on_sensors)
        if handoff.dropped:
            self._emit("gap", f"{handoff.dropped} sensor blocks arrived before the plant "
                       "described itself and were dropped", "warning")
        red = self.pipe.reduction
        level: m.Severity = "warning" if red.cond > self.settings.cond_warn else "info"
        self._emit("reduction", f"{self.table.n_channels} channels, reduction condition "
                   f"number {red.cond:.3g}", level, {"cond": red.cond})

    def close(self, status: str = "terminated", reason: str = "DAQ stopped") -> None:
        self._stop.set()
        # A run that has ended but whose last blocks are still on their way (a lab stopped
        # right after its last run): let them in first, within close_linger_s.
        deadline = time.monotonic() + self.settings.recording.close_linger_s
        while self.recording.pending is not None and time.monotonic() < deadline:
            with self.lock:
                self.recording.poll(self.k_now, self._drive_end, time.monotonic())
            time.sleep(0.02)
        with self.lock:
            self.recording.close(status, reason, self.k_now)
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # the session may already be closing
                log.debug("undeclare failed", exc_info=True)
        self._subs = []

    def _emit(self, kind: str, message: str, severity: m.Severity = "info",
              data: dict[str, Any] | None = None, k: int | None = None) -> None:
        k = self.k_now if k is None else k
        ev = m.Event(k=k, source="daq", kind=kind, message=message,
                     severity=severity, data=data or {})
        log.log({"info": logging.INFO, "warning": logging.WARNING}.get(severity, logging.ERROR),
                message)
        self._pub_events.put(self._codec.encode(ev))
        with self.lock:
            rec = self.recording.rec
            if rec is not None:
                self.recording.guard("event", rec.add_event, ev)

    # --- hot path ------------------------------------------------------------------------

    def on_sensors(self, blk: m.SensorBlock) -> None:
        key = self.link.keys.sensors
        if blk.n_channels != self.table.n_channels:
            self.link.count_error(key, ProtoError(
                f"n_channels {blk.n_channels}, the channel table has {self.table.n_channels}"))
            return
        if blk.plant_session and self.plant_session and blk.plant_session != self.plant_session:
            self._other_plant(blk)
            return
        if self._session and blk.drive_session != self._session and \
                not m.may_start_session(blk.drive_session, blk.k0):
            # Not a controller that just started (its ticks count from 0): a stray or forged
            # block, never reduced (as the plant refuses it: driver.rules). The chaos suite's
            # forged block (session 0, k0 10^6 s ahead) had reset the DAQ's clock, and no
            # motion's feedback held until the DAQ was restarted.
            self.link.count_error(self.link.keys.sensors, ProtoError(
                f"sensor block k0={blk.k0} of drive session {blk.drive_session}: not the "
                f"session followed ({self._session}) nor the start of a new one"))
            return
        arrival = time.perf_counter()
        volts = blk.volts_array()
        with self.lock:
            self._on_sensors(blk, volts)
            self.loop.record(blk.k0, blk.n_ticks, arrival, time.perf_counter() - arrival,
                             self._drive_realtime, blk.drive_session)

    def _on_sensors(self, blk: m.SensorBlock, volts: np.ndarray) -> None:
        """The sensor block through the reduction (the caller holds self.lock)."""
        if self._refused is not None:
            self._publish_invalid(blk)
            return
        accel, rep = self.pipe.process(blk.k0, volts)
        if rep.switched:
            self._excluded_list = list(rep.excluded)  # a new list: sent ones stay intact
            self._mask[:] = False
            self._mask[self._excluded_list] = True
        out = m.Accel6Block.of(seq=self.accel_seq, k0=blk.k0, accel=accel, valid=rep.valid,
                               excluded_channels=self._excluded_list, cond=rep.cond,
                               source_seq=blk.seq, session=blk.drive_session,
                               plant_tripped=blk.watchdog_tripped,
                               plant_session=blk.plant_session)
        self._pub_accel.put(self._codec.encode(out))
        self.accel_seq += 1
        self._after_block(blk, volts, accel, out, rep)

    def _publish_invalid(self, blk: m.SensorBlock, clock: bool = True) -> None:
        """accel6 for a plant whose channels the DAQ refused, or of a plant session it
        has no description of: zeros, valid = False."""
        out = m.Accel6Block.of(seq=self.accel_seq, k0=blk.k0,
                               accel=np.zeros((blk.n_ticks, m.N_DOF)), valid=False,
                               source_seq=blk.seq, session=blk.drive_session,
                               plant_tripped=blk.watchdog_tripped,
                               plant_session=blk.plant_session)
        self._pub_accel.put(self._codec.encode(out))
        self.accel_seq += 1
        if clock:
            self._clock(blk)

    def _other_plant(self, blk: m.SensorBlock) -> None:
        """A block of another plant session than the described one (a swapped plant,
        maybe beside its predecessor): not reduced, not recorded, published invalid with its
        session (the controller learns of the swap from it); a session not seen before is
        asked for its description."""
        with self.lock:
            self.other_plant_blocks += 1
            self._publish_invalid(blk, clock=False)
            new = blk.plant_session not in self._plant_sessions
            self._plant_sessions.add(blk.plant_session)
        if new:
            log.warning("sensor blocks of plant session %s, the table describes %s: reading "
                        "its description", blk.plant_session, self.plant_session)
            threading.Thread(target=self._refetch_plant_info, args=(blk.plant_session,),
                             daemon=True, name="plant-info").start()

    def _clock(self, blk: m.SensorBlock) -> None:
        """The DAQ's tick: the latest block's end, within one controller session. Another
        session's ticks are another clock: the tracker and the tick start over with it
        (a restarted controller counts from 0 again)."""
        if blk.drive_session != self._session:
            self._session = blk.drive_session
            self.tracker = TickTracker()
            self.k_now = blk.k0 + blk.n_ticks
        else:
            self.k_now = max(self.k_now, blk.k0 + blk.n_ticks)

    def _after_block(self, blk: m.SensorBlock, volts: np.ndarray, accel: np.ndarray,
                     out: m.Accel6Block, rep: BlockReport) -> None:
        self._clock(blk)
        adm = self.tracker.admit(blk.k0, blk.n_ticks)
        if adm.gap is not None:
            self._emit("gap", f"sensor ticks {adm.gap[0]}..{adm.gap[1]} missing", "warning",
                       {"k_start": adm.gap[0], "k_end": adm.gap[1]})
        if rep.changes:
            self._health_events(rep)
        self.ring.push(blk.k0, accel)
        self.recording.applied_seen = bool(blk.force_applied_n)
        self.recording.truth_seen = bool(blk.accel6_true)
        self._history.append((blk, out))  # for a run whose start document comes late
        if self.recording.rec is not None:
            self._record(blk, volts, accel, out)

    def _record(self, blk: m.SensorBlock, volts: np.ndarray, accel: np.ndarray,
                out: m.Accel6Block) -> None:
        """Record the block's ticks inside the run's window (a run's first and last block
        may be cut)."""
        rows = self.recording.window(blk.k0, blk.n_ticks, blk.drive_session)
        rec = self.recording.rec
        if rows is None or rec is None:
            return
        applied = blk.force_applied_n_array()
        truth = self._truth_of(blk)
        a, b = rows
        if (a, b) != (0, blk.n_ticks):
            blk, out = _cut(blk, a, b), _cut(out, a, b)
            volts, accel = volts[a:b], accel[a:b]
            applied = applied[a:b] if applied is not None else None
            truth = truth[a:b] if truth is not None else None
        self.recording.guard("sensors", rec.add_sensors, blk, volts, applied, truth)
        self.recording.guard("accel6", rec.add_accel6, out, accel, self._mask)

    def _truth_of(self, blk: m.SensorBlock) -> np.ndarray | None:
        """The block's true accel6 (B, 6) SI, or None when absent or mis-sized (counted)."""
        try:
            return blk.accel6_true_array()
        except ProtoError as exc:
            self.link.count_error(self.link.keys.sensors, exc)
            return None

    def _health_events(self, rep: BlockReport) -> None:
        for ev in self.health_events.of_block(rep, self.pipe.reduction):
            self._emit(ev.kind, ev.message, ev.severity, ev.data)

    # --- other subscriptions -------------------------------------------------------------

    def on_drive(self, blk: m.DriveBlock) -> None:
        with self.lock:
            self._drive_history.append(blk)
            if blk.session != self._drive_session:  # another controller's clock
                self._drive_session, self._drive_end = blk.session, 0
            self._drive_end = max(self._drive_end, blk.k0 + blk.n_ticks)
            self._drive_realtime = blk.realtime
            self._record_drive(blk)

    def _record_drive(self, blk: m.DriveBlock) -> None:
        rec = self.recording.rec
        rows = self.recording.window(blk.k0, blk.n_ticks, blk.session) \
            if rec is not None else None
        if rec is None or rows is None:
            return
        force = blk.force_n_array()
        a, b = rows
        if (a, b) != (0, blk.n_ticks):
            blk, force = _cut(blk, a, b), force[a:b]
        self.recording.guard("drive", rec.add_drive, blk, force)

    def on_run(self, doc: m.RunDoc) -> None:
        t0 = time.perf_counter()
        prepared = None
        if doc.kind == "start" and self._drive_realtime:
            # Realtime: the file is made outside the lock, so the sensor path does not wait
            # for it (100-300 ms: the controller's feedback watchdog is 100 ms); the blocks
            # meanwhile are in the history and recorded below. Fast pacing makes it under
            # the lock: emulated time moves only as the DAQ answers, the history stays short.
            # A run still open (the identification before a test, waiting for its last
            # blocks) is closed outside the lock too: 70-80 ms of HDF5 held the sensor
            # path past the watchdog at every test's start.
            with self.lock:
                closing = self.recording.detach("superseded",
                                                f"new run {doc.run_uid} started", doc.k)
            if closing is not None:
                self.recording.finish_close(closing)
            red = self.pipe.reduction
            prepared = self.recording.prepare(doc, red.matrix_v, red.cond)
        with self.lock:
            if doc.kind == "start":
                self.products.set_lines(lines_from(doc))
                red = self.pipe.reduction
                self.recording.open(doc, red.matrix_v, red.cond, prepared)
                self.loop.run_started()
                # Arrived before the start document. Most of the history (1 s of it, 200
                # blocks in realtime) ends before the run's start tick: skipped before
                # being decoded (decoding it all had held the lock ~2 ms at every start).
                start = self.recording.k_start
                for blk, out in self._history:
                    if blk.k0 + blk.n_ticks > start:
                        self._record(blk, blk.volts_array(), out.accel_array(), out)
                for drive in self._drive_history:
                    if drive.k0 + drive.n_ticks > start:
                        self._record_drive(drive)
            else:
                rec = self.recording.rec
                if rec is not None and rec.meta.run_uid not in ("", doc.run_uid):
                    log.warning("stop for run %s while recording %s", doc.run_uid,
                                rec.meta.run_uid)
                self.products.set_lines(())
                self.recording.finish(doc.exit_status or "stopped", doc.reason, doc.k,
                                      time.monotonic())
        took_s = time.perf_counter() - t0
        if took_s > 0.1 and prepared is None:  # the sensor path waited that long (the disk)
            log.warning("run document %s %s took %.0f ms to handle", doc.kind, doc.run_uid,
                        1e3 * took_s)

    def on_frf(self, msg: m.FrfMsg) -> None:
        with self.lock:
            self.recording.frf(msg)

    def on_results(self, msg: m.ResultsMsg) -> None:
        with self.lock:
            rec = self.recording.rec
            if rec is not None:
                self.recording.guard("results", rec.add_results, msg)

    def on_event(self, ev: m.Event) -> None:
        if ev.source == "daq":
            return  # our own events are recorded where they are emitted
        with self.lock:
            self.recording.event(ev)

    def _on_presence(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            with self.lock:  # (a run that had ended closes when its last blocks are in)
                if self.recording.rec is not None and self.recording.pending is None:
                    self.recording.close("fault", "controller lost", self.k_now)

    def _on_plant_presence(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._plant_gone = True
        elif self._plant_gone:  # a plant (re)started: it may describe another rig
            self._plant_gone = False
            threading.Thread(target=self._refetch_plant_info, daemon=True,
                             name="plant-info").start()

    def _refetch_plant_info(self, plant_session: str = "") -> None:
        try:
            info, session = fetch_plant_info_from(self.link, self.settings.plant_info_timeout_s,
                                                  self._stop, plant_session=plant_session)
        except TimeoutError as exc:
            with self.lock:  # gone again: a later block of it asks once more
                self._plant_sessions.discard(plant_session)
            self._emit("plant_info", f"the plant came back but did not describe itself: {exc}",
                       "error")
            return
        self.reconfigure(info, session)

    def reconfigure(self, info: m.PlantInfo, plant_session: str = "") -> None:
        """The plant described itself again (from plant_session). Same channels: the table
        stays. Other channels: a new reduction (a run being recorded ends, its channels are
        gone). Channels that cannot resolve six DOF: refused, and accel6 is invalid until a
        usable plant comes. Either way, blocks of that session are reduced from now on."""
        with self.lock:
            if plant_session:
                self.plant_session = plant_session
                self._plant_sessions.add(plant_session)
        if info.channels == self.info.channels:
            with self.lock:
                self.info = self.recording.info = info
                self._refused = None  # the table in use fits this plant
            return
        try:
            table = ChannelTable.from_channels(info.channels)
            pipe = Accel6Pipeline(table, self.settings.health, self.settings.cond_max)
        except (SpanError, ChannelTableError) as exc:
            with self.lock:
                self._refused = f"plant {info.rig} refused: {exc}"
            self._emit("plant_refused", f"{self._refused}; accel6 invalid until a usable "
                       "plant describes itself", "error", {"rig": info.rig})
            return
        with self.lock:
            if self.recording.rec is not None:
                self.recording.close("fault", "plant changed its channels", self.k_now)
            self.info, self.table, self.pipe = info, table, pipe
            self.recording.info, self.recording.table = info, table
            self._mask = np.zeros(table.n_channels, dtype=bool)
            self._excluded_list = []
            self.health_events.reset(list(table.names))
            self._refused = None
        self._emit("reduction", f"plant {info.rig} re-described: {table.n_channels} channels, "
                   f"reduction condition number {pipe.reduction.cond:.3g}", "info",
                   {"cond": pipe.reduction.cond, "rig": info.rig})

    # --- periodic (main thread) ----------------------------------------------------------

    def tick(self, now_s: float | None = None) -> None:
        """Publish lines, spectrum, stream and status; flush the recording when due."""
        now_s = time.monotonic() if now_s is None else now_s
        ui_due = now_s >= self._next_ui
        staged = None
        with self.lock:
            # a finished run: closed below, outside the lock
            closing = self.recording.detach_finished(self.k_now, self._drive_end, now_s)
            if ui_due:
                self._next_ui = now_s + 1.0 / self.settings.ui_rate_hz
                snap = self.products.snapshot(self.ring, self.products.snapshot_ticks())
                status = self._status()
                budget = self._budget()
            if now_s >= self._next_flush:
                # Staged here, written below (the file's io lock held in between): the
                # flush's HDF5 writes, ~6 ms every 0.5 s in realtime, had held this lock,
                # and the sensor path waited for them.
                self._next_flush = now_s + self.settings.recording.flush_interval_s
                staged = self.recording.stage_flush(self.k_now)
        if closing is not None:
            self.recording.finish_close(closing)
        if staged is not None:
            self.recording.write_staged(staged, self.lock)
        if not ui_due:
            return
        if snap is not None:
            k_start, x = snap
            for name, msg in (("lines", self.products.lines(k_start, x, budget)),
                              ("spectrum", self.products.spectrum_msg(k_start, x)),
                              ("stream", self.products.stream(k_start, x))):
                if msg is not None:
                    self._pubs[name].put(self._codec.encode(msg))
        self._pubs["status"].put(self._codec.encode(status))

    def _budget(self) -> CalibrationBudget | None:
        """The calibration budget of the current reduction (recomputed when it changes)."""
        red = self.pipe.reduction
        if self._budget_of is not red:
            self._budget_of, self._budget_q = red, calibration_budget(red, self.table)
        return self._budget_q

    def _status(self) -> m.DaqStatus:
        red = self.pipe.reduction
        return m.DaqStatus(k=self.k_now, excluded_channels=list(red.excluded),
                           cond=red.cond, valid=red.spans, recording=self.recording.path,
                           blocks_in=self.tracker.blocks, gaps=self.tracker.gaps,
                           decode_errors=dict(self.link.decode_errors),
                           loop=self.loop.info())


def _cut(blk: Any, a: int, b: int) -> Any:
    """The header of a block cut to its rows [a, b) (the arrays are cut by the caller)."""
    return msgspec.structs.replace(blk, k0=blk.k0 + a, n_ticks=b - a)
