"""What the UI knows about the lab, gathered from Zenoh into one thread-safe view.

Zenoh callbacks only decode, store and count (a few microseconds): they never block, so
the UI can never slow the lab through back-pressure. The web side reads snapshots at its
own bounded rate (`frames.py`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from microvib.master_ui.core.live import DwellView, StreamRing
from microvib.master_ui.core.sweep_live import SweepLive
from microvib.master_ui.core.validation import FrfTable, frf_table
from microvib.master_ui.report_data import load_dwell
from microvib.master_ui.shell.client import ControllerClient, Follower
from microvib.master_ui.shell.plant import fetch_plant_info
from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError, check_arrays
from microvib.proto.states import Seq
from microvib.proto.transport import Link

log = logging.getLogger("microvib.ui")
MAX_EVENTS = 500
MAX_HISTORY = 200


class LabView:
    """Latest state of every service, the FRF, results, run history and the live stream."""

    def __init__(self, link: Link, recordings_dir: str = "runs",
                 stream_capacity: int = 32768) -> None:
        self.link = link
        self.keys = link.keys
        self.lock = threading.Lock()
        self.alive: dict[str, float] = {}  # service -> wall time it appeared
        self.plant_info: m.PlantInfo | None = None
        self.plant_status: m.PlantStatus | None = None
        self.daq_status: m.DaqStatus | None = None
        self.lines: m.LinesMsg | None = None
        self.spectrum: m.SpectrumMsg | None = None
        self.frf_msg: m.FrfMsg | None = None
        self.frf: FrfTable | None = None
        self.events: deque[dict[str, Any]] = deque(maxlen=MAX_EVENTS)
        self.event_id = 0
        self.runs: dict[str, dict[str, Any]] = {}  # run_uid -> history entry
        self.results: m.ResultsMsg | None = None
        self.stream = StreamRing(stream_capacity)
        # The steady state of the last test, from its recording once the DAQ has closed it:
        # the page shows it after the run as the paper's Figures 9-11 do. (In fast pacing
        # the 5 Hz wall-clock stream rarely samples a dwell that lasts 0.1 s of wall time.)
        self.dwell: DwellView | None = None
        self.recordings_dir = Path(recordings_dir)
        self.recording_paths: dict[str, str] = {}  # run uid -> file, from DAQ events
        self.closed_recordings: deque[str] = deque(maxlen=MAX_HISTORY)
        self.versions = {"plant_info": 0, "frf": 0, "results": 0, "runs": 0, "loaded": 0,
                         "sweep": 0}
        self.sweep_live = SweepLive()  # the sweep being run (or last run), for its plot
        self.received: dict[str, int] = {}
        self.loaded_spec_json = ""  # the controller's loaded test (GetStatus), "" when none
        self.current_run: dict[str, Any] | None = None  # the run in progress (start doc)
        self._log_synced = False  # the controller's events log back-filled (GetLog)
        self._wake = threading.Event()  # the info loop has something to ask the controller
        self.client = ControllerClient(link.session, link.keys)
        self.follower = Follower(link)
        self.follower.listeners.append(self._on_controller)
        self._stop = threading.Event()
        self._frf_wanted = True  # ask the controller for its FRF once it is there
        self._spec_wanted = True  # ask it for its loaded test (after each test_loaded)
        self._declare()
        self._info_thread = threading.Thread(target=self._fetch_info_loop, daemon=True,
                                             name="plant-info")
        self._info_thread.start()

    # --- subscriptions ------------------------------------------------------------------

    def _declare(self) -> None:
        k, link = self.keys, self.link
        self._subs = [
            link.subscribe(k.daq_stream, Codec(m.StreamMsg), self._on_stream),
            link.subscribe(k.daq_spectrum, Codec(m.SpectrumMsg), self._on_spectrum),
            link.subscribe(k.daq_lines, Codec(m.LinesMsg), self._store("lines")),
            link.subscribe(k.daq_status, Codec(m.DaqStatus), self._store("daq_status")),
            link.subscribe(k.plant_status, Codec(m.PlantStatus), self._store("plant_status")),
            link.subscribe(k.events("plant"), Codec(m.Event), self._on_event),
            link.subscribe(k.events("daq"), Codec(m.Event), self._on_event),
            link.session.liveliness().declare_subscriber(k.alive_all, self._on_presence,
                                                         history=True),
        ]

    def _count(self, what: str) -> None:
        self.received[what] = self.received.get(what, 0) + 1

    def _store(self, attr: str):
        def handler(msg: Any) -> None:
            with self.lock:
                setattr(self, attr, msg)
                self._count(attr)
        return handler

    def _on_stream(self, msg: m.StreamMsg) -> None:
        accel = msg.accel_array()
        with self.lock:
            self.stream.append(msg.k0, msg.decimation, accel)
            self._count("stream")

    def _on_spectrum(self, msg: m.SpectrumMsg) -> None:
        with self.lock:
            self.spectrum = msg
            self._count("spectrum")

    def _on_presence(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).rsplit("/", 1)[-1]
        gone = sample.kind == zenoh.SampleKind.DELETE
        with self.lock:
            if gone:
                self.alive.pop(service, None)
            else:
                self.alive[service] = time.time()
        self._add_event({"source": "ui", "kind": "presence",
                         "severity": "warning" if gone else "info",
                         "message": f"{service} {'gone' if gone else 'alive'}", "k": None})
        if service == "plant" and not gone:
            with self.lock:
                self.plant_info = None  # a (re)started plant may describe another rig
        if service == "controller" and not gone:
            self._frf_wanted = True
            self._spec_wanted = True
            self._wake.set()

    def _on_event(self, ev: m.Event) -> None:
        if ev.kind == "test_loaded":  # by any station or tool: ask which (off this thread)
            self._spec_wanted = True
            self._wake.set()
        path = ev.data.get("path") if ev.source == "daq" else None
        if ev.kind == "recording_opened" and isinstance(path, str):
            with self.lock:
                self.recording_paths[str(ev.data.get("run_uid", ""))] = path
                while len(self.recording_paths) > MAX_HISTORY:
                    self.recording_paths.pop(next(iter(self.recording_paths)))
                self.versions["runs"] += 1  # the history can link the file now
        elif ev.kind == "recording_closed" and isinstance(path, str):
            with self.lock:
                self.closed_recordings.append(path)
                self.versions["runs"] += 1  # its status in the history changes
        self._add_event({"source": ev.source, "kind": ev.kind, "severity": ev.severity,
                         "message": ev.message, "k": ev.k})

    def _add_event(self, entry: dict[str, Any]) -> None:
        with self.lock:
            self.event_id += 1
            self.events.append({"id": self.event_id, "wall": time.time(), **entry})

    def _on_controller(self, msg: Any) -> None:
        match msg:
            case m.Event():
                self._on_event(msg)
            case m.FrfMsg():
                table = frf_table(msg)
                with self.lock:
                    self.frf_msg, self.frf = msg, table
                    self.versions["frf"] += 1
            case m.ResultsMsg():
                with self.lock:
                    if self.sweep_live.on_results(msg):  # a sweep's profile: its own view
                        self.versions["sweep"] += 1
                        if msg.final and msg.run_uid in self.runs:
                            self.runs[msg.run_uid]["results"] = msg
                            self.versions["runs"] += 1
                        return
                    self.results = msg
                    self.versions["results"] += 1
                    run = self.runs.get(msg.run_uid)
                    if run is not None:
                        run["results"] = msg
                        self.versions["runs"] += 1
            case m.RunDoc():
                self._on_run_doc(msg)
            case m.ControllerStatus(sequencer_state=Seq.RAMP_UP) if self.dwell is not None:
                with self.lock:  # a new test: forget the previous steady state
                    self.dwell = None

    def _on_run_doc(self, doc: m.RunDoc) -> None:
        with self.lock:
            if self.sweep_live.on_run_doc(doc):
                self.versions["sweep"] += 1
            if doc.kind == "start":
                self.current_run = {"run_uid": doc.run_uid, "test": doc.test_name,
                                    "kind": str(doc.metadata.get("kind", "")),
                                    "spec_json": doc.spec_json,
                                    "frf_fill": doc.metadata.get("frf_fill", [])}
                if doc.metadata.get("kind") == "test":  # a new test: no old results shown
                    self.results = None
                    self.versions["results"] += 1
            elif self.current_run is not None and self.current_run["run_uid"] == doc.run_uid:
                self.current_run = {**self.current_run, "exit_status": doc.exit_status,
                                    "reason": doc.reason}
            run = self.runs.setdefault(doc.run_uid, {"run_uid": doc.run_uid,
                                                     "test": doc.test_name, "results": None,
                                                     "exit_status": "", "reason": "",
                                                     "started": time.time(), "spec_json": ""})
            if doc.kind == "start":
                run["spec_json"] = doc.spec_json
                run["metadata"] = doc.metadata
            else:
                run["exit_status"], run["reason"] = doc.exit_status, doc.reason
                run["stopped"] = time.time()
                if doc.metadata.get("kind") == "test":
                    threading.Thread(target=self._load_dwell, args=(doc.run_uid,),
                                     daemon=True, name="dwell").start()
            while len(self.runs) > MAX_HISTORY:
                self.runs.pop(next(iter(self.runs)))
            self.versions["runs"] += 1

    def _load_dwell(self, run_uid: str, timeout_s: float = 15.0) -> None:
        """Read the dwell of a finished test from its recording, once the DAQ has announced
        that it closed the file (never while the DAQ may still write it)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self._stop.is_set():
            with self.lock:
                path = self.recording_paths.get(run_uid)
                closed = path is not None and path in self.closed_recordings
            if path is not None and closed:
                if not Path(path).exists():  # the DAQ runs elsewhere: try our directory
                    path = str(self.recordings_dir / Path(path).name)
                break
            self._stop.wait(0.05)
        else:
            log.info("no closed recording of %s: the page keeps the live view", run_uid)
            return
        assert path is not None  # the loop breaks only on a closed recording
        try:
            dwell = load_dwell(path, run_uid)
        except Exception as exc:  # a file the DAQ wrote otherwise than expected
            log.warning("dwell of %s from %s: %s", run_uid, path, exc)
            return
        if dwell is not None:
            with self.lock:
                self.dwell = dwell

    # --- plant description ----------------------------------------------------------------

    def _fetch_info_loop(self) -> None:
        """Keep asking plant/info until a plant answers; again after the plant restarts."""
        while not self._stop.is_set():
            if self.plant_info is None:
                try:
                    info = fetch_plant_info(self.link, timeout_s=1.0)
                except Exception:  # the session is closing
                    log.debug("plant/info query failed", exc_info=True)
                    info = None
                if info is not None:
                    with self.lock:
                        self.plant_info = info
                        self.versions["plant_info"] += 1
            if self._frf_wanted and "controller" in self.alive:
                self._frf_wanted = False
                self._sync_frf()
            if self._spec_wanted and "controller" in self.alive:
                self._spec_wanted = False
                self._sync_spec()
            if not self._log_synced and "controller" in self.alive:
                self._sync_log()
            self._wake.wait(0.5)
            self._wake.clear()

    def _sync_spec(self) -> None:
        """The controller's loaded test: the page shows it, whoever loaded it."""
        try:
            reply = self.client.status()
        except TimeoutError:
            self._spec_wanted = True
            return
        if reply.ok:
            with self.lock:
                self.loaded_spec_json = str(reply.data.get("spec_json", ""))
                self.versions["loaded"] = self.versions.get("loaded", 0) + 1

    def _sync_log(self) -> None:
        """Back-fill the events log from the controller's ring (GetLog) when this UI
        started after the controller: a restarted UI shows the same log."""
        try:
            reply = self.client.send(m.GetLog())
        except TimeoutError:
            return
        self._log_synced = True
        if not reply.ok:
            return
        with self.lock:
            seen = {(e.get("k"), e.get("kind"), e.get("message")) for e in self.events}
            listed = reply.data.get("events", [])
            old = [e for e in (listed if isinstance(listed, list) else [])
                   if isinstance(e, dict) and (e.get("k"), e.get("kind"), e.get("message"))
                   not in seen]
            kept = list(self.events)
            self.events.clear()
            for e in old:  # the controller's older entries first, then what came live
                self.event_id += 1
                self.events.append({"id": self.event_id, "wall": None,
                                    "source": e.get("source", "controller"),
                                    "kind": e.get("kind", ""),
                                    "severity": e.get("severity", "info"),
                                    "message": e.get("message", ""), "k": e.get("k")})
            for e in kept:
                self.event_id += 1
                self.events.append({**e, "id": self.event_id})

    def _sync_frf(self) -> None:
        """The controller's current FRF (GetFrf, read-only), if the UI has none yet."""
        if self.frf_msg is not None:
            return
        try:
            reply = self.client.get_frf()
        except TimeoutError:
            self._frf_wanted = True
            return
        raw = reply.data.get("frf") if reply.ok else None
        if raw is None:
            return
        try:
            msg = msgspec.convert(raw, m.FrfMsg)
            check_arrays(msg)
        except (msgspec.ValidationError, ProtoError) as exc:
            self.link.count_error(f"{self.keys.controller_cmd}#get_frf", exc)
            return
        self._on_controller(msg)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self.follower.close()
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # already closed with the session
                log.debug("undeclare failed", exc_info=True)
