"""The controller process: Zenoh wiring around the task and the PLC core.

Subscriptions and the command queryable only put mail into the task's Inbox (commands by
way of the task's preparer, which computes their predictions from the PLC's inputs without
changing anything: Plc.prepare); the task thread is the only one that changes the PLC.
Presence: the controller declares its own liveliness token and watches the plant's and the
DAQ's; losing either is a fault. A plant that comes back (restarted or reconnected) is
asked for plant/info again: the PLC re-configures (I/O back through INIT and PREOP) before
anything drives it.
"""

from __future__ import annotations

import gc
import logging
import secrets
import signal
import threading
import time
from typing import Annotated, Any, Literal

import zenoh
from pydantic import Field, model_validator

from microvib.controller.core import kernels
from microvib.controller.core.plc import Plc
from microvib.controller.core.sessions import PlantSessions
from microvib.controller.core.settings import PlcSettings
from microvib.controller.shell.pacing import TaskStats
from microvib.controller.shell.presence import PeerPresence
from microvib.controller.shell.task import Alert, Inbox, Task, TaskConfig
from microvib.proto import messages as m
from microvib.proto import realtime as rt
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.settings import Frozen, LinkSettings
from microvib.proto.states import Presence
from microvib.proto.transport import Link, fetch_plant_info_from

log = logging.getLogger("microvib.controller")
# Realtime: a 5 ms task with 25-times oversampled I/O (as a TwinCAT task with oversampling
# terminals; the control loop closes per line window, seconds, so 5 ms of I/O latency is
# immaterial, and the PLC's 100 ms feedback watchdog is 20 blocks). The cost is per
# message, not per tick: an idle realtime lab on the 2-core AMD host costs 138 % of one
# core at B = 10, 83 % at B = 25, 49 % at B = 50. At B = 10 the DAQ, recording, ran with a
# 20-30 ms backlog of sensor blocks and every paper-table5 run aborted on the feedback
# watchdog (0.2-33 s in); at B = 25 they complete (README). B = 5 and 10 remain settings.
# how long closing waits for each of the task's helper threads (a fit basis being computed)
HELPER_JOIN_S = 2.0
DEFAULT_BLOCK = {"fast": 250, "realtime": 25, "step": 250}
# Fast pacing keeps at most this much emulated time in flight ahead of the feedback: the PLC
# then always acts on feedback at most 100 ms old, and a lost plant or DAQ is noticed within
# 100 ms emulated of its last block (as a 100 ms EtherCAT watchdog would). The pipeline is
# bound by CPU, not by round trips, so two 250-tick blocks in flight run as fast as eight.
FAST_LEAD_TICKS = 500
MAX_FAST_WINDOW = 8
DEFAULT_WINDOW = {"realtime": 4, "step": 1}


class ControllerSettings(Frozen):
    """Settings of the controller process (TOML section keys = field names)."""

    link: LinkSettings = LinkSettings()
    pace: Literal["fast", "realtime", "step"] = "fast"
    block_ticks: Annotated[int, Field(ge=1, le=5000)] | None = None
    # Blocks in flight; default: fast as many as fit in FAST_LEAD_TICKS (at most 8).
    window_blocks: Annotated[int, Field(ge=1, le=64)] | None = None
    # Fast/step pacing: how long to wait for a block's feedback before declaring it missing.
    # Long, because a wall-clock verdict would make fast runs depend on machine load; a lost
    # plant or DAQ is detected by its liveliness token instead.
    feedback_timeout_s: Annotated[float, Field(gt=0, le=60)] = 5.0
    status_period_s: Annotated[float, Field(gt=0, le=10)] = 0.2
    # Realtime pacing: blocks late by up to this much are caught up; after a longer stall
    # (a host that takes the CPU away) the deadlines move on instead of releasing the
    # missed blocks in a burst whose feedback would trip the PLC's 100 ms watchdog.
    realtime_slip_ms: Annotated[float, Field(gt=0, le=1000)] = 20.0
    # Fast and step pacing at rest: after a lost plant or DAQ came back, the outputs stay
    # down this long (wall s) after its last return, while its links may still flap.
    peer_settle_s: Annotated[float, Field(ge=0, le=10)] = 1.0
    # an outside plant (`microvib lab --plant external`) may come much later: up to a day
    plant_info_timeout_s: Annotated[float, Field(gt=0, le=86_400)] = 60.0
    stats_window_blocks: Annotated[int, Field(ge=16, le=10_000_000)] = 8192
    # The first drive epoch, ms (0: the start time). Epochs are compared within a session
    # only, so a host clock that is behind is harmless; the chaos suite sets it to prove so.
    epoch_start_ms: Annotated[int, Field(ge=0, le=2**62)] = 0
    # SCHED_FIFO, locked memory, 1 ns timer slack: in realtime pacing (proto/realtime.py)
    realtime: rt.RealtimeSettings = rt.RealtimeSettings()
    plc: PlcSettings = PlcSettings()

    @model_validator(mode="after")
    def _realtime_block(self) -> ControllerSettings:
        if self.pace == "realtime" and self.block_size > 50:
            raise ValueError("block_ticks: at most 50 in realtime pacing (a 10 ms task)")
        return self

    @property
    def block_size(self) -> int:
        return self.block_ticks or DEFAULT_BLOCK[self.pace]

    @property
    def window(self) -> int:
        if self.window_blocks:
            return self.window_blocks
        if self.pace == "fast":
            return max(1, min(MAX_FAST_WINDOW, FAST_LEAD_TICKS // self.block_size))
        return DEFAULT_WINDOW[self.pace]


class ZenohOutput:
    """TaskOutput over Zenoh: drive blocks on plant/drive, everything else by type."""

    def __init__(self, link: Link) -> None:
        keys = link.keys
        self._codec: Codec[Any] = Codec(object)
        self._drive = link.publisher(keys.drive, express=True)
        self._by_type: dict[type, zenoh.Publisher] = {
            m.ControllerStatus: link.publisher(keys.controller_status),
            m.Event: link.publisher(keys.controller_events),
            m.RunDoc: link.publisher(keys.controller_run),
            m.FrfMsg: link.publisher(keys.controller_frf),
            m.ResultsMsg: link.publisher(keys.controller_results),
        }

    def drive(self, block: m.DriveBlock) -> None:
        self._drive.put(self._codec.encode(block))

    def publish(self, msg: Any) -> None:
        pub = self._by_type.get(type(msg))
        if pub is None:
            log.error("no key for outgoing %s", type(msg).__name__)
            return
        pub.put(self._codec.encode(msg))


def timed_run_uid(name: str, wall_ns: int, rand: int) -> str:
    """A unique, sortable run uid: UTC start time to the millisecond, a 16-bit random part
    (two runs in the same millisecond), then the test name for people:
    "20261217T032012345Z-3fa9-table5". Sorting the strings sorts the runs by start."""
    ms = wall_ns // 1_000_000
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(ms // 1000))
    return f"{stamp}{ms % 1000:03d}Z-{rand & 0xFFFF:04x}-{name}"


def _new_uid(name: str, counter: int, k: int) -> str:
    """Run uids that never repeat, even across controller restarts (the core's default is
    deterministic, for tests)."""
    return timed_run_uid(name, time.time_ns(), secrets.randbits(16))


class ControllerService:
    """Opens the link, wires callbacks to the inbox, runs the task until stopped."""

    def __init__(self, settings: ControllerSettings) -> None:
        self.settings = settings
        kernels.warm_up()  # not inside the first realtime block
        self.link = Link(settings.link, "controller", announce=False)
        self.inbox = Inbox()
        cfg = TaskConfig(pace=settings.pace, block_ticks=settings.block_size,
                         window_blocks=settings.window,
                         epoch=settings.epoch_start_ms or time.time_ns() // 1_000_000,
                         feedback_timeout_s=settings.feedback_timeout_s,
                         status_period_s=settings.status_period_s,
                         slip_s=settings.realtime_slip_ms / 1e3,
                         collect_between_runs=settings.pace == "realtime",
                         peer_settle_s=settings.peer_settle_s)
        # The PLC's feedback watchdog must allow for the blocks the shell keeps in flight.
        plc_settings = settings.plc.model_copy(update={"credit_window_blocks": cfg.window_blocks})
        plc = Plc(plc_settings, block_ticks=cfg.block_ticks, tick_rate_hz=m.TICK_RATE_HZ,
                  uid_source=_new_uid)
        self.task = Task(cfg, plc, self.inbox, ZenohOutput(self.link),
                         TaskStats(window=settings.stats_window_blocks),
                         extra_counters=self._decode_counters,
                         on_new_plant=self._on_plant_session)
        self._cmd_codec: Codec[Any] = Codec(m.Command)
        self._plant_lost = False
        # A swapped plant's successor holds the same token key: the router reports no new
        # token while both are up; a status from a session never seen is a new plant.
        self._plant_lock = threading.Lock()
        self._sessions = PlantSessions()
        self._rechecking = False  # a peer check after a mislabelled token loss is running
        self._presence = PeerPresence()
        self._declare()
        self.link.announce()  # last: present means subscribed and answering commands

    def _decode_counters(self) -> dict[str, int]:
        return {f"decode_errors:{key}": n for key, n in self.link.decode_errors.items()}

    def _declare(self) -> None:
        keys, link = self.link.keys, self.link
        self._subs = [
            link.subscribe(keys.accel6, Codec(m.Accel6Block),
                           lambda b: self.inbox.put(self.inbox.feedback, b)),
            # A recording that failed (a full disk) stops the run it records.
            link.subscribe(keys.events("daq"), Codec(m.Event), self._on_daq_event),
            link.subscribe(keys.plant_status, Codec(m.PlantStatus), self._on_plant_status),
            # history: tokens present now arrive as declarations too, so that zenoh resolves
            # their later loss by the right key (without it, a peer's loss was seen as a
            # loss of this process's own token now and then)
            link.session.liveliness().declare_subscriber(keys.alive_all, self._on_presence,
                                                         history=True),
        ]
        self._queryable = link.session.declare_queryable(keys.controller_cmd, self._on_query)

    def _on_daq_event(self, ev: m.Event) -> None:
        if ev.kind == "recording_failed":
            self.inbox.put(self.inbox.aborts, ev.message)  # "recording failed: <cause>"

    def _on_presence(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr).rsplit("/", 1)[-1]
        if service == "controller" and sample.kind == zenoh.SampleKind.DELETE:
            # Our own token cannot be gone while we run: some peer's loss under the wrong
            # key. Ask who is still there (off zenoh's callback thread).
            # Seen in storms (every ~100 ms for seconds, in the chaos suite around
            # SIGSTOPs and restarts): one check at a time, and said once per storm.
            with self._plant_lock:
                if self._rechecking:
                    return
                self._rechecking = True
            log.warning("liveliness: a token loss reported as our own; checking the peers")
            threading.Thread(target=self._recheck_peers, daemon=True).start()
            return
        if service not in ("plant", "daq"):
            return
        present = sample.kind != zenoh.SampleKind.DELETE
        self._presence.heard(service, present)
        if not present:
            self._peer_lost(service)
            return
        self.inbox.put(self.inbox.alerts, Alert(service, Presence.BACK))
        if service == "plant" and self._plant_lost:
            # A restarted (or reconnected) plant may describe another rig: ask again before
            # driving it (off the zenoh callback thread).
            self._plant_lost = False
            threading.Thread(target=self._refetch_plant_info, daemon=True).start()

    def _on_plant_status(self, st: m.PlantStatus) -> None:
        self._on_plant_session(st.session)

    def _on_plant_session(self, plant_session: str) -> None:
        """A plant session never seen while another one is described, from its status or
        from feedback the DAQ stamped with it: a new plant came (its token is the old one's
        key): ask it for its description (off zenoh's and the task's thread)."""
        with self._plant_lock:
            if not self._sessions.on_status(plant_session):
                return
        log.warning("a new plant session %s beside %s: reading its description",
                    plant_session, self._sessions.current)
        threading.Thread(target=self._reread_plant, args=(plant_session,),
                         daemon=True).start()

    def _reread_plant(self, plant_session: str) -> None:
        ok = False
        try:
            self._ask_plant_info(self.settings.plant_info_timeout_s, plant_session)
            ok = True
        except TimeoutError as exc:  # gone again, or never a plant: a later status retries
            log.error("a new plant session did not describe itself: %s", exc)
        finally:
            with self._plant_lock:
                self._sessions.reread_done(plant_session, ok)

    def _recheck_peers(self) -> None:
        asked = self._presence.ask()
        try:
            alive = self.link.alive_services(timeout_s=1.0)
        except Exception:  # the session is closing
            log.debug("liveliness query failed", exc_info=True)
            return
        finally:
            with self._plant_lock:
                self._rechecking = False
        for service in self._presence.answer(asked, alive):
            self._peer_lost(service)

    def _peer_lost(self, service: str) -> None:
        self._plant_lost = self._plant_lost or service == "plant"
        self.inbox.put(self.inbox.alerts, Alert(service, Presence.LOST))

    def _refetch_plant_info(self) -> None:
        try:
            self._ask_plant_info(self.settings.plant_info_timeout_s)
        except TimeoutError as exc:
            log.error("the plant came back but did not describe itself: %s", exc)

    def _on_query(self, query: zenoh.Query) -> None:
        key = self.link.keys.controller_cmd
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            cmd = self._cmd_codec.decode(payload)
        except ProtoError as exc:
            self.link.count_error(key, exc)
            self._reply(query, m.CmdReply(ok=False, field="payload",
                                          error=f"malformed command: {exc}"))
            return
        self.task.submit(cmd, lambda r: self._reply(query, r))

    def _reply(self, query: zenoh.Query, reply: m.CmdReply) -> None:
        try:
            query.reply(self.link.keys.controller_cmd, self._cmd_codec.encode(reply))
        finally:
            query.drop()

    def fetch_plant_info(self) -> None:
        """Wait until the plant and the DAQ are present (like an EtherCAT master that brings
        the bus up only when its slaves answer), ask plant/info until the plant answers
        (bounded), then hand it to the task."""
        deadline = time.monotonic() + self.settings.plant_info_timeout_s
        while time.monotonic() < deadline and not self.task._stop.is_set():
            if {"plant", "daq"} <= self.link.alive_services(timeout_s=0.5):
                break
            time.sleep(0.1)
        self._ask_plant_info(max(0.1, deadline - time.monotonic()))

    def _ask_plant_info(self, timeout_s: float, plant_session: str = "") -> None:
        """Hand the plant's description (of `plant_session`, if given) to the task;
        TimeoutError if none came in time."""
        info, session = fetch_plant_info_from(self.link, timeout_s, self.task._stop,
                                              plant_session=plant_session)
        with self._plant_lock:
            self._sessions.described(session)
        self.inbox.put(self.inbox.plant_info, (info, session))

    def run(self) -> None:
        info_thread = threading.Thread(target=self._fetch_guarded, daemon=True)
        info_thread.start()
        gc.collect()
        gc.freeze()  # start-up objects never become GC work in the hot loop
        if self.task.cfg.collect_between_runs:
            gc.disable()  # the task collects between runs instead
        self.task.run()

    def _fetch_guarded(self) -> None:
        try:
            self.fetch_plant_info()
        except TimeoutError as exc:
            log.error("%s", exc)
            self.task.stop()

    def close(self) -> None:
        self.task.stop()
        self.task.join_helpers(HELPER_JOIN_S)
        self.link.close()


def serve(settings: ControllerSettings) -> int:
    # Compiled before the real-time priority: a compile at SCHED_FIFO holds a core for
    # seconds and can exhaust the real-time budget, after which the kernel stalls every
    # real-time task for the rest of the second (it tripped a realtime lab at start).
    kernels.warm_up()
    if rt.wanted(settings.realtime, settings.pace == "realtime"):
        # before the session opens: its threads (the feedback callbacks) inherit it
        log.info("%s", rt.apply(settings.realtime, "controller").summary())
    service = ControllerService(settings)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: service.task.stop())
    log.info("controller up: pace %s, block %d ticks, window %d, rig %s", settings.pace,
             settings.block_size, settings.window, settings.link.rig)
    try:
        service.run()
    finally:
        service.close()
    return 0
