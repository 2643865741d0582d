"""The controller's cyclic task: read feedback, update the PLC, write the drive block.

The loop body is `read(); update(); write()` per block of B ticks: read hands the arrived
feedback to the PLC (its accounting is core.feedback.FeedbackLedger), update lets the PLC
handle its mail and compute the block, write publishes it. What decides *when* a block
runs is the pacing policy (`pacing.py`). The task talks to the outside only through
an `Inbox` (filled by transport callbacks on other threads) and a `TaskOutput` (publishes),
so it runs the same over Zenoh, in-process in tests, and in the benchmark.
"""

from __future__ import annotations

import gc
import logging
import math
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import msgspec
import numpy as np

from microvib.controller.core.feedback import FeedbackLedger, Take
from microvib.controller.core.plc import PlcSnapshot
from microvib.controller.shell.pacing import Pace, RealtimeClock, TaskStats
from microvib.controller.shell.prefetch import BasisPrefetcher, CommandPreparer
from microvib.proto import messages as m
from microvib.proto.states import ACTIVE, Io, Presence, Seq

log = logging.getLogger("microvib.controller")
MOTIONS = (m.Start, m.Identify, m.Jog)  # commands that begin a motion (DriveBlock.motion)
PLANT_SWAPPED = "plant changed since identification: feedback of plant session {new} " \
    "(the I/O was described by {old}) during a run"
PLANT_TRIPPED = ("plant watchdog tripped: legs held at zero force until Reset and a new "
                 "start")


def new_session_id() -> int:
    """A random 63-bit controller session id, never 0 (0 means unknown on the wire)."""
    return secrets.randbits(63) or 1


class PlcCore(Protocol):
    """What the task needs from the PLC core (microvib.controller.core.plc.Plc)."""

    io: Io
    seq: Seq
    io_hold: str
    info: m.PlantInfo | None

    def configure(self, info: m.PlantInfo) -> None: ...
    def command(self, cmd: Any, k: int, prepared: Any = None) -> m.CmdReply: ...
    def prepare(self, cmd: Any) -> Any: ...
    def feedback(self, k0: int, accel: np.ndarray, valid: bool) -> None: ...
    def feedback_missing(self, k0: int) -> None: ...
    def fault(self, cause: str, k: int) -> None: ...
    def drive(self, k0: int, out: np.ndarray) -> None: ...
    def snapshot(self) -> PlcSnapshot: ...
    def take_outbox(self) -> list[Any]: ...
    def take_basis_requests(self) -> list[tuple[np.ndarray, int, str]]: ...
    def rest_check(self, k: int, hold: str = "") -> None: ...


class TaskOutput(Protocol):
    def drive(self, block: m.DriveBlock) -> None: ...
    def publish(self, msg: Any) -> None: ...


Reply = Callable[[m.CmdReply], None]


@dataclass(frozen=True)
class Alert:
    """A peer service's presence changed (its liveliness token went or came back)."""

    service: str
    change: Presence

    def __str__(self) -> str:
        return f"{self.service} {self.change.value}"


@dataclass
class Inbox:
    """Thread-safe mailbox between transport callbacks and the task thread."""

    feedback: deque[m.Accel6Block] = field(default_factory=deque)
    # a command, where its reply goes, and what was computed for it beforehand (or None)
    commands: deque[tuple[Any, Reply, Any]] = field(default_factory=deque)
    alerts: deque[Alert] = field(default_factory=deque)
    # why the running motion must stop (the DAQ's "recording failed: <cause>")
    aborts: deque[str] = field(default_factory=deque)
    # a plant's description and the session id of the plant that gave it ("" unknown)
    plant_info: deque[tuple[m.PlantInfo, str]] = field(default_factory=deque)
    wake: threading.Condition = field(default_factory=threading.Condition)

    def put(self, queue: deque[Any], item: Any) -> None:
        with self.wake:
            queue.append(item)
            self.wake.notify()

    def wait(self, timeout_s: float) -> None:
        with self.wake:
            if not (self.feedback or self.commands or self.alerts or self.plant_info
                    or self.aborts):
                self.wake.wait(timeout_s)


@dataclass(frozen=True)
class TaskConfig:
    pace: Pace
    block_ticks: int
    window_blocks: int
    epoch: int
    feedback_timeout_s: float = 5.0
    status_period_s: float = 0.2
    slip_s: float = 0.02  # realtime: a stall longer than this moves the deadlines on
    # realtime: no garbage collection while something moves (a full pass can stall the
    # task 36 ms); one pass each time the sequencer comes to rest, between runs
    collect_between_runs: bool = False
    session: int = 0  # 0: draw a random one (new_session_id)
    # a peer lost and back: the outputs stay down this long after the last return (wall
    # s), its links may still flap (a cut cable plugged in again reconnects in bursts)
    peer_settle_s: float = 1.0


class Task:
    """One controller task. `run()` blocks until `stop()`; everything PLC happens here."""

    def __init__(self, cfg: TaskConfig, plc: PlcCore, inbox: Inbox, out: TaskOutput,
                 stats: TaskStats | None = None,
                 extra_counters: Callable[[], Mapping[str, int]] | None = None,
                 on_new_plant: Callable[[str], None] | None = None) -> None:
        self.cfg = cfg
        # Called (task thread) with a plant session whose feedback came but whose
        # description the task does not have: the shell reads it.
        self.on_new_plant = on_new_plant or (lambda _session: None)
        self.plant_session = ""         # the plant session the PLC is configured from
        self.extra_counters = extra_counters or dict
        self.plc = plc
        self.inbox = inbox
        self.out = out
        self.stats = stats or TaskStats()
        self.n = 0                      # next block to produce
        self.ledger = FeedbackLedger(cfg.block_ticks)
        self.other_session = 0          # feedback blocks of another controller session
        self.other_plant = 0            # feedback blocks of another plant session
        self._plants_flagged: set[str] = set()
        # Session identity (proto/README.md): ticks are this session's; `motion` counts the
        # motions begun, from tick `motion_k` on (a tripped plant waits for a newer one).
        self.session = cfg.session or new_session_id()
        self.motion = 0
        self.motion_k = 0
        self.granted_k = 0              # step pacing: ticks granted so far
        self._step_waiters: list[tuple[int, Reply]] = []
        self.lost: set[str] = set()     # services whose presence token went away
        self._peer_back_at = -math.inf  # monotonic s of the last return of a lost service
        self._force = np.zeros((cfg.block_ticks, m.N_LEGS))
        self._stop = threading.Event()
        self._last_status = 0.0
        self._configured = False
        self.epoch = cfg.epoch          # drive blocks' epoch: new with each I/O bring-up
        self._clock = RealtimeClock(cfg.block_ticks * m.TICK_S, self.stats, cfg.slip_s)
        self._was_active = False
        self._bases = BasisPrefetcher()
        self._commands = CommandPreparer(plc.prepare, lambda cmd, reply, prepared: inbox.put(
            inbox.commands, (cmd, reply, prepared)))

    def join_helpers(self, timeout_s: float) -> None:
        """After stop(): wait (at most timeout_s each) for the threads that work ahead of
        the task to end (BasisPrefetcher.join says why)."""
        self._bases.join(timeout_s)
        self._commands.join(timeout_s)

    def submit(self, cmd: Any, reply: Reply) -> None:
        """A command for the task (any thread): prepared first, in arrival order."""
        self._commands.put(cmd, reply)

    @property
    def k(self) -> int:
        return self.n * self.cfg.block_ticks

    def stop(self) -> None:
        self._stop.set()
        self._bases.stop()
        self._commands.stop()
        with self.inbox.wake:
            self.inbox.wake.notify()

    # --- the loop ------------------------------------------------------------------------

    def run(self) -> None:
        while not self._stop.is_set():
            if not self._ready_for_block():
                continue
            released = self._clock.release(self.n) if self.cfg.pace == "realtime" \
                else time.perf_counter()
            self._read()
            self._update()
            self._write()
            if self.cfg.pace == "realtime":
                self._clock.finished(self.n - 1, released)
            else:
                exec_us = (time.perf_counter() - released) * 1e6
                self.stats.record(0.0, exec_us, False)
        self._publish_status(force=True)

    def _ready_for_block(self) -> bool:
        """Handle mail; False while the task has to wait (idle hold, no credit, no grant)."""
        self._handle_mail()
        if not self._configured:
            self.inbox.wait(0.05)
            return False
        if self.cfg.pace == "step":
            if self.k + self.cfg.block_ticks > self.granted_k:
                self._finish_steps()
                self._flush_outbox()
                self.inbox.wait(self.cfg.status_period_s)
                self._publish_status()
                return False
            return True
        if self.cfg.pace == "fast" and not self._busy():
            # Idle hold: collect what is in flight, then let emulated time stand still
            # until a command gives the task something to do.
            self._await_feedback(self.k)
            # Feedback lost meanwhile, or a peer lost or just back: the outputs wait, before
            # a motion command is taken and after a Reset.
            self.plc.rest_check(self.k, self._io_hold())
            self._handle_mail()
            self.plc.rest_check(self.k, self._io_hold())
            if not self._busy():
                # What the PLC said while the last feedback came in (a fault: a peer lost)
                # must not wait for a block that an idle task will not make.
                self._flush_outbox()
                self.inbox.wait(self.cfg.status_period_s)
                self._publish_status()
            return False
        if self.cfg.pace == "realtime" and self.stats.cycle_count == 0:
            self._clock.restart(self.n)
        return True

    def _read(self) -> None:
        """Consume feedback; in fast/step pacing wait for the credit of block n - W."""
        if self.cfg.pace != "realtime":
            self._await_feedback(self.ledger.credit_k(self.n, self.cfg.window_blocks,
                                                      io_up=self.plc.io == Io.OP))
        else:
            self._consume_feedback()

    def _update(self) -> None:
        """The PLC handles its mail, then computes this block's drive."""
        self._handle_mail()
        self.plc.drive(self.k, self._force)

    def _write(self) -> None:
        if self.cfg.collect_between_runs:
            self._collect_at_rest()
        self._bases.put(self.plc.take_basis_requests())
        k0 = self.k
        self.out.drive(m.DriveBlock.of(seq=self.n, epoch=self.epoch, k0=k0,
                                       force_n=self._force,
                                       realtime=self.cfg.pace == "realtime",
                                       session=self.session, motion=self.motion))
        self.n += 1
        self._flush_outbox()
        self._publish_status()

    def _collect_at_rest(self) -> None:
        active = self.plc.seq in ACTIVE
        if self._was_active and not active:
            gc.collect()  # what the run left in reference cycles, before the next one
        self._was_active = active

    def _flush_outbox(self) -> None:
        for msg in self.plc.take_outbox():
            if isinstance(msg, m.RunDoc):  # a run's ticks are this session's
                msg = msgspec.structs.replace(msg, session=self.session)
                if msg.kind == "start":
                    self.stats.run_started()
            self.out.publish(msg)

    # --- feedback ------------------------------------------------------------------------

    def _feedback_timeout(self) -> float:
        # While the plant or DAQ is known to be gone, nothing will come back: do not stall
        # the ramp-down on a long wait.
        return 0.02 if self.lost else self.cfg.feedback_timeout_s

    def _await_feedback(self, need_k: int) -> None:
        """Consume feedback up to tick need_k, waiting for it; never beyond need_k, so the
        PLC sees block n - W's feedback, no earlier one, when it makes block n (in fast and
        step pacing the run then does not depend on how quickly feedback happens to come)."""
        deadline = time.monotonic() + self._feedback_timeout()
        while self.ledger.next_k < need_k and not self._stop.is_set():
            self._consume_feedback(need_k)
            if self.ledger.next_k >= need_k:
                return
            if time.monotonic() > deadline:
                self.plc.feedback_missing(self.ledger.missing())
                deadline = time.monotonic() + self._feedback_timeout()
                continue
            with self.inbox.wake:  # not inbox.wait(): later feedback already waiting in the
                self.inbox.wake.wait(0.01)  # inbox would make this loop spin
            self._handle_alerts()
            # a peer lost meanwhile: its feedback will not come, do not wait the long timeout
            deadline = min(deadline, time.monotonic() + self._feedback_timeout())

    def _consume_feedback(self, limit_k: int | None = None) -> None:
        """Hand arrived feedback to the PLC in tick order (blocks starting before limit_k)."""
        fb = self.inbox.feedback
        while fb:
            block = fb[0]
            if block.session not in (0, self.session):
                # Another controller session's feedback (a predecessor's blocks still on
                # the way): its ticks are not ours.
                fb.popleft()
                self.other_session += 1
                continue
            if block.plant_session and self.plant_session \
                    and block.plant_session != self.plant_session:
                fb.popleft()  # a swapped plant's (the DAQ did not reduce it)
                self._other_plant(block.plant_session)
                continue
            take = self.ledger.sort(block.k0, block.n_ticks, self.k, limit_k)
            if take is Take.LATER:
                break
            fb.popleft()
            if take is not Take.USE:
                continue
            for k0 in self.ledger.missing_before(block.k0):
                self.plc.feedback_missing(k0)
            if block.plant_tripped:
                self._plant_tripped(block.k0)
            self.ledger.used(block.k0, block.n_ticks, block.valid)
            self.plc.feedback(block.k0, block.accel_array(), block.valid)

    def _other_plant(self, plant_session: str) -> None:
        """Feedback from a plant session the PLC is not configured from: the plant was
        swapped (its successor may run beside it for a while). A motion on it cannot go on:
        FAULT with the cause at once (the DAQ stamps the first such block, before any
        status of the new plant could tell); its description is asked for once."""
        self.other_plant += 1
        if self.plc.seq in ACTIVE:
            self.plc.fault(PLANT_SWAPPED.format(new=plant_session, old=self.plant_session),
                           self.k)
        if plant_session not in self._plants_flagged:
            self._plants_flagged.add(plant_session)
            self.on_new_plant(plant_session)

    def _plant_tripped(self, k0: int) -> None:
        """Feedback of the current motion says the plant's watchdog tripped: its legs are
        held at zero force (driver.rules.SafeLatch), so the motion cannot go on; FAULT, so
        that only an operator's Reset and a new motion drive them again."""
        if k0 >= self.motion_k and self.plc.seq in ACTIVE:
            self.plc.fault(PLANT_TRIPPED, self.k)

    # --- mail: commands, alerts, plant description ---------------------------------------

    def _handle_mail(self) -> None:
        news = bool(self.inbox.plant_info or self.inbox.alerts or self.inbox.aborts)
        while self.inbox.plant_info:
            info, plant_session = self.inbox.plant_info.popleft()
            if self._configured and plant_session and plant_session == self.plant_session \
                    and info == self.plc.info and self.plc.seq in ACTIVE:
                # The same plant process describing itself again during a motion (its token
                # came back: a link flap; or a late reply to a re-read the flap started
                # before this motion): nothing changed, so no re-configuration (it had
                # faulted the next run "plant re-configured": the chaos suite); a new epoch
                # all the same, which a plant whose watchdog tripped meanwhile (its tick
                # ran on, the blocks of this epoch stale to it) follows at once, so that the
                # motion's ramp-down gets its feedback. At rest it is a bring-up (below).
                self.epoch += 1
                continue
            if self._configured:
                # A plant that came back: a new session of the I/O. Blocks of the old one
                # still on their way are stale to a plant whose watchdog tripped.
                self.epoch += 1
            self.plc.configure(info)
            self.plant_session = plant_session
            self._plants_flagged.discard(plant_session)
            self._configured = True
        self._handle_alerts()
        while self.inbox.commands:
            cmd, reply, prepared = self.inbox.commands.popleft()
            self._command(cmd, reply, prepared)
        if news:  # a re-configuration or a fault while idle: its events must not wait
            self._flush_outbox()  # for the next block or command
            self._publish_status(force=True)

    def _handle_alerts(self) -> None:
        """Presence changes: a service lost is a fault; back, it is no longer waited out."""
        while self.inbox.aborts:
            # The run's data cannot be kept (a full disk): stop it, ramped, exit "abort"
            # with the cause as its reason; nothing is lost, so no FAULT.
            reason = self.inbox.aborts.popleft()
            if self.plc.seq in ACTIVE:
                self.plc.command(m.Abort(reason=reason), self.k)
        while self.inbox.alerts:
            alert = self.inbox.alerts.popleft()
            if alert.change is Presence.BACK:
                if alert.service in self.lost:
                    self._peer_back_at = time.monotonic()
                self.lost.discard(alert.service)
                continue
            self.lost.add(alert.service)
            self.plc.fault(str(alert), self.k)

    def _command(self, cmd: Any, reply: Reply, prepared: Any = None) -> None:
        match cmd:
            case m.StepTicks(n_ticks=n):
                if self.cfg.pace != "step":
                    reply(m.CmdReply(ok=False, field="cmd",
                                     error=f"step needs pace 'step' (running {self.cfg.pace})"))
                elif n % self.cfg.block_ticks:
                    reply(m.CmdReply(ok=False, field="n_ticks",
                                     error=f"n_ticks must be a multiple of the block size "
                                           f"{self.cfg.block_ticks}"))
                else:
                    self.granted_k = max(self.granted_k, self.k) + n
                    self._step_waiters.append((self.granted_k, reply))
            case m.Shutdown():
                reply(m.CmdReply(ok=True, state="SHUTDOWN"))
                self.plc.command(m.Abort(reason="controller shutdown"), self.k)
                self.stop()
            case _:
                answer = self.plc.command(cmd, self.k, prepared)
                if answer.ok and isinstance(cmd, MOTIONS):
                    self.motion += 1
                    self.motion_k = self.k
                reply(msgspec.structs.replace(answer, data={**answer.data, "k": self.k}))
                self._flush_outbox()
                self._publish_status(force=True)

    def _finish_steps(self) -> None:
        """Step pacing: reply to StepTicks callers whose ticks are done and fed back."""
        self._await_feedback(self.k)
        self._consume_feedback()
        done = [w for w in self._step_waiters if w[0] <= self.k]
        self._step_waiters = [w for w in self._step_waiters if w[0] > self.k]
        for _, reply in done:
            reply(m.CmdReply(ok=True, data={"k": self.k}, state=self.plc.seq.value))

    # --- status --------------------------------------------------------------------------

    def _busy(self) -> bool:
        if self.plc.seq in ACTIVE:
            return True
        # Bring the I/O up to OP: that needs blocks to flow once (not while it is held).
        return self.plc.io not in (Io.OP, Io.INIT) and self.plc.seq != Seq.FAULT \
            and not self.plc.io_hold

    def _io_hold(self) -> str:
        """Why the outputs may not come up now, "" if nothing holds them: a peer lost, or
        back less than peer_settle_s ago."""
        if self.lost:
            return f"waiting for {', '.join(sorted(self.lost))}"
        settled_in = self._peer_back_at + self.cfg.peer_settle_s - time.monotonic()
        if settled_in > 0:
            return f"peers back, links settling ({settled_in:.1f} s)"
        return ""

    def status(self) -> m.ControllerStatus:
        snap = self.plc.snapshot()
        counters = {**snap.counters, **self.ledger.counters, **self.extra_counters(),
                    "feedback_other_session": self.other_session,
                    "feedback_other_plant": self.other_plant}
        return m.ControllerStatus(
            k=self.k, pace=self.cfg.pace, block_ticks=self.cfg.block_ticks,
            runtime_state=snap.runtime_state, io_state=snap.io_state,
            sequencer_state=snap.sequencer_state, test_name=snap.test_name,
            phase=snap.phase, progress=snap.progress, task=self.stats.info(),
            fault_cause=snap.fault_cause, counters=counters, epoch=self.epoch,
            session=self.session)

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_status >= self.cfg.status_period_s:
            self._last_status = now
            self.out.publish(self.status())
