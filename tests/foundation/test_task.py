"""The controller task's pacing and tick accounting, in-process with a stand-in PLC and an
echo plant (no Zenoh): credit window, idle hold, step grants, missing feedback."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest

from microvib.controller.core.plc import PlcSnapshot
from microvib.controller.shell.prefetch import BasisPrefetcher, CommandPreparer
from microvib.controller.shell.task import Alert, Inbox, Task, TaskConfig
from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.states import Io, Presence, Runtime, Seq


class CountingPlc:
    """Stand-in PLC: busy for `busy_ticks` after a Jog, force = tick index on leg 1."""

    def __init__(self) -> None:
        self.busy_until = -1
        self.k = 0
        self.feedback_k: list[int] = []
        self.missing: list[int] = []
        self.faults: list[str] = []
        self.info: Any = None
        self.configured = 0
        self.io_hold = ""
        self.holds: list[str] = []

    def configure(self, info: m.PlantInfo) -> None:
        self.info = info
        self.configured += 1

    def rest_check(self, k: int, hold: str = "") -> None:
        self.io_hold = hold
        self.holds.append(hold)

    def prepare(self, cmd: Any) -> None:
        return None

    def command(self, cmd: Any, k: int, prepared: Any = None) -> m.CmdReply:
        if isinstance(cmd, m.Jog):
            self.busy_until = k + int(cmd.duration_s * m.TICK_RATE_HZ)
        return m.CmdReply(ok=True, state=self._seq(k))

    def _seq(self, k: int) -> Seq:
        return Seq.RUNNING if k < self.busy_until else Seq.IDLE

    io = Io.OP

    @property
    def seq(self) -> Seq:
        return self._seq(self.k)

    def feedback(self, k0: int, accel: np.ndarray, valid: bool) -> None:
        self.feedback_k.append(k0)

    def feedback_missing(self, k0: int) -> None:
        self.missing.append(k0)

    def fault(self, cause: str, k: int) -> None:
        self.faults.append(cause)

    def drive(self, k0: int, out: np.ndarray) -> None:
        self.k = k0 + out.shape[0]
        out[:] = 0.0
        out[:, 0] = np.arange(k0, k0 + out.shape[0])

    def snapshot(self) -> PlcSnapshot:
        return PlcSnapshot(runtime_state=Runtime.RUN, io_state=Io.OP,
                           sequencer_state=self._seq(self.k), test_name="", phase="",
                           progress=0.0, fault_cause="", counters={})

    def take_outbox(self) -> list[Any]:
        return []

    def take_basis_requests(self) -> list[Any]:
        return []


class EchoPlant:
    """TaskOutput that turns each drive block straight into an accel6 block (optionally
    dropping some), as plant + DAQ would."""

    def __init__(self, inbox: Inbox, drop_k0: frozenset[int] = frozenset()) -> None:
        self.inbox = inbox
        self.drop_k0 = drop_k0
        self.drives: list[m.DriveBlock] = []
        self.published: list[Any] = []

    def drive(self, block: m.DriveBlock) -> None:
        self.drives.append(block)
        if block.k0 in self.drop_k0:
            return
        accel = m.Accel6Block(seq=block.seq, k0=block.k0, n_ticks=block.n_ticks,
                              accel=pack(np.zeros((block.n_ticks, 6))))
        self.inbox.put(self.inbox.feedback, accel)

    def publish(self, msg: Any) -> None:
        self.published.append(msg)


def _run(pace: str, commands: list[Any], drop: frozenset[int] = frozenset(),
         window: int = 3, timeout_s: float = 0.05) -> tuple[CountingPlc, EchoPlant, Task]:
    inbox = Inbox()
    plc = CountingPlc()
    out = EchoPlant(inbox, drop)
    task = Task(TaskConfig(pace=pace, block_ticks=50, window_blocks=window, epoch=7,
                           feedback_timeout_s=timeout_s, status_period_s=0.01),
                plc, inbox, out)
    inbox.put(inbox.plant_info, (object(), ""))
    replies: list[m.CmdReply] = []
    done = threading.Event()

    def last_reply(r: m.CmdReply) -> None:
        replies.append(r)
        done.set()

    for cmd in commands[:-1]:
        inbox.put(inbox.commands, (cmd, replies.append, None))
    inbox.put(inbox.commands, (commands[-1], last_reply, None))
    thread = threading.Thread(target=task.run, daemon=True)
    thread.start()
    assert done.wait(10), "the task never answered"
    if pace != "step":
        # wait (bounded) until the jog is over and the task holds again
        for _ in range(500):
            if not task._busy() and task.ledger.next_k >= task.k:
                break
            threading.Event().wait(0.01)
    task.stop()
    thread.join(5)
    assert not thread.is_alive()
    task.replies = replies  # type: ignore[attr-defined]
    return plc, out, task


def test_fast_pacing_runs_the_jog_and_holds_time_when_idle() -> None:
    plc, out, _ = _run("fast", [m.Jog(leg=1, freq_hz=10, amplitude_n=1,
                                         duration_s=0.1)])
    ks = [b.k0 for b in out.drives]
    assert ks == list(range(0, 500, 50)), "exactly the jog's ticks, then the clock holds"
    assert plc.feedback_k == ks and not plc.missing
    assert all(b.epoch == 7 and b.n_ticks == 50 for b in out.drives)
    forces = np.concatenate([b.force_n_array()[:, 0] for b in out.drives])
    np.testing.assert_array_equal(forces, np.arange(500))


def test_fast_pacing_counts_missing_feedback_and_goes_on() -> None:
    plc, out, task = _run("fast", [m.Jog(leg=1, freq_hz=10, amplitude_n=1,
                                         duration_s=0.1)], drop=frozenset({100, 250}))
    assert plc.missing == [100, 250]
    assert task.ledger.counters["feedback_missing"] == 2
    assert [b.k0 for b in out.drives] == list(range(0, 500, 50))


def test_step_pacing_runs_exactly_the_granted_ticks() -> None:
    _, out, task = _run("step", [m.StepTicks(n_ticks=300)], window=1)
    assert [b.k0 for b in out.drives] == [0, 50, 100, 150, 200, 250]
    assert task.replies[-1].ok and task.replies[-1].data["k"] == 300  # type: ignore[attr-defined]


def test_step_refuses_a_grant_that_is_not_whole_blocks() -> None:
    _, out, task = _run("step", [m.StepTicks(n_ticks=30)], window=1)
    reply = task.replies[-1]  # type: ignore[attr-defined]
    assert not reply.ok and reply.field == "n_ticks" and not out.drives


@pytest.mark.parametrize("pace", ["fast"])
def test_credit_window_bounds_blocks_in_flight(pace: str) -> None:
    inbox = Inbox()
    plc = CountingPlc()
    held: list[m.DriveBlock] = []

    class Holding(EchoPlant):
        def drive(self, block: m.DriveBlock) -> None:
            held.append(block)

    task = Task(TaskConfig(pace=pace, block_ticks=50, window_blocks=3, epoch=1,
                           feedback_timeout_s=5.0, status_period_s=0.01),
                plc, inbox, Holding(inbox))
    inbox.put(inbox.plant_info, (object(), ""))
    inbox.put(inbox.commands, (m.Jog(leg=1, freq_hz=1, amplitude_n=1,
                                     duration_s=1.0), lambda r: None, None))
    thread = threading.Thread(target=task.run, daemon=True)
    thread.start()
    for _ in range(200):  # bounded wait for the window to fill
        if len(held) >= 3:
            break
        threading.Event().wait(0.01)
    threading.Event().wait(0.1)
    assert len(held) == 3, "no more than W blocks before any feedback"
    task.stop()
    thread.join(10)


class FaultingPlc(CountingPlc):
    """A stand-in PLC whose fault() says so in an event, as the real one does."""

    def __init__(self) -> None:
        super().__init__()
        self.outbox: list[Any] = []

    def fault(self, cause: str, k: int) -> None:
        super().fault(cause, k)
        self.outbox.append(m.Event(k=k, source="controller", kind="fault",
                                   message=cause, severity="error"))

    def take_outbox(self) -> list[Any]:
        out, self.outbox = self.outbox, []
        return out


def test_a_fault_found_while_idle_is_published_without_another_block() -> None:
    """The jog is over; its last feedback never comes because the plant died: the fault
    the loss causes goes out at once (an idle fast task makes no block to carry it)."""
    inbox, plc = Inbox(), FaultingPlc()
    out = EchoPlant(inbox, drop_k0=frozenset({150}))
    task = Task(TaskConfig(pace="fast", block_ticks=50, window_blocks=2, epoch=7,
                           feedback_timeout_s=30.0, status_period_s=0.01), plc, inbox, out)
    inbox.put(inbox.plant_info, (object(), ""))
    inbox.put(inbox.commands, (m.Jog(leg=1, freq_hz=10, amplitude_n=1,
                                     duration_s=200 / m.TICK_RATE_HZ), lambda r: None, None))
    thread = threading.Thread(target=task.run, daemon=True)
    thread.start()
    try:
        for _ in range(500):
            if len(out.drives) == 4:
                break
            threading.Event().wait(0.01)
        assert len(out.drives) == 4, "the jog's four blocks went out"
        inbox.put(inbox.alerts, Alert("plant", Presence.LOST))
        for _ in range(500):
            if any(isinstance(x, m.Event) and x.kind == "fault" for x in out.published):
                break
            threading.Event().wait(0.01)
        faults = [x for x in out.published if isinstance(x, m.Event) and x.kind == "fault"]
        assert [f.message for f in faults] == ["plant lost"]
        assert len(out.drives) == 4
    finally:
        task.stop()
        thread.join(5)
    assert not thread.is_alive()


def test_feedback_of_another_plant_session_faults_the_motion_and_asks_for_it() -> None:
    """A swapped plant: from tick 150 on the DAQ stamps the feedback with a plant session
    the task was not described by. That feedback never reaches the PLC; the running motion
    faults with "plant changed since identification" at once, and the shell is asked once
    for the new session's description."""
    inbox, plc = Inbox(), CountingPlc()
    asked: list[str] = []

    class SwappedAt150(EchoPlant):
        def drive(self, block: m.DriveBlock) -> None:
            self.drives.append(block)
            accel = m.Accel6Block(seq=block.seq, k0=block.k0, n_ticks=block.n_ticks,
                                  accel=pack(np.zeros((block.n_ticks, 6))),
                                  plant_session="bb" if block.k0 >= 150 else "aa")
            self.inbox.put(self.inbox.feedback, accel)

    task = Task(TaskConfig(pace="fast", block_ticks=50, window_blocks=2, epoch=7,
                           feedback_timeout_s=0.05, status_period_s=0.01),
                plc, inbox, SwappedAt150(inbox), on_new_plant=asked.append)
    inbox.put(inbox.plant_info, (object(), "aa"))
    inbox.put(inbox.commands, (m.Jog(leg=1, freq_hz=10, amplitude_n=1,
                                     duration_s=0.1), lambda r: None, None))
    thread = threading.Thread(target=task.run, daemon=True)
    thread.start()
    try:
        for _ in range(500):
            if task.k >= 500 and not task._busy():
                break
            threading.Event().wait(0.01)
    finally:
        task.stop()
        thread.join(5)
    assert not thread.is_alive()
    assert plc.feedback_k == [0, 50, 100], "no feedback of the other plant reaches the PLC"
    assert plc.faults and all(f.startswith("plant changed since identification: feedback "
                                           "of plant session bb") for f in plc.faults)
    assert asked == ["bb"] and task.other_plant >= 1


def test_the_same_plant_session_describing_itself_again_during_a_motion_is_a_new_epoch(
) -> None:
    """A link flap makes the plant's token come and go; each return asks plant/info. A
    late reply of the same plant process, same description, arriving during the motion
    that started after the I/O came up again must not re-configure it (the chaos suite: it
    faulted the next run "plant re-configured during a run"), only start a new epoch. At
    rest it is a bring-up; another session or description during a motion re-configures."""
    inbox, plc = Inbox(), CountingPlc()
    task = Task(TaskConfig(pace="fast", block_ticks=50, window_blocks=2, epoch=7),
                plc, inbox, EchoPlant(inbox))
    info, other = "rig-a", "rig-b"  # the stand-in PLC compares them as a PlantInfo would
    for item, moving, configured, epoch in (
            ((info, "aa"), False, 1, 7), ((info, "aa"), False, 2, 8),
            ((info, "aa"), True, 2, 9), ((other, "aa"), True, 3, 10),
            ((other, "bb"), True, 4, 11), ((other, "bb"), True, 4, 12)):
        plc.busy_until = 10**9 if moving else -1
        inbox.put(inbox.plant_info, item)
        task._handle_mail()
        assert (plc.configured, task.epoch) == (configured, epoch), (item, moving)

def test_a_peer_lost_and_back_holds_the_outputs_until_its_links_settle(monkeypatch) -> None:
    """A cut link reconnects in bursts: its token comes back, goes, comes back. The
    outputs stay down while a peer is lost and for peer_settle_s after its last return
    (the chaos suite: a jog started between two bursts tripped the plant's watchdog);
    a peer seen for the first time (start-up) holds nothing."""
    from microvib.controller.shell import task as task_module
    now = [100.0]
    monkeypatch.setattr(task_module.time, "monotonic", lambda: now[0])
    inbox, plc = Inbox(), CountingPlc()
    task = Task(TaskConfig(pace="fast", block_ticks=50, window_blocks=2, epoch=7,
                           peer_settle_s=1.0), plc, inbox, EchoPlant(inbox))
    inbox.put(inbox.alerts, Alert("daq", Presence.BACK))
    task._handle_mail()
    assert task._io_hold() == ""
    inbox.put(inbox.alerts, Alert("plant", Presence.LOST))
    task._handle_mail()
    assert task._io_hold() == "waiting for plant"
    now[0] += 5.0
    inbox.put(inbox.alerts, Alert("plant", Presence.BACK))
    task._handle_mail()
    now[0] += 0.6
    assert task._io_hold().startswith("peers back, links settling (0.4 s)")
    now[0] += 0.5
    assert task._io_hold() == ""



def test_commands_reach_the_task_prepared_in_order_with_an_estop_ahead():
    """Commands are prepared (their predictions) on the preparer's thread and handed on
    in arrival order; an EStop is handed on at once, even while a Load is prepared."""
    gate = threading.Event()
    delivered: list[tuple[str, Any]] = []

    def prepare(cmd: Any) -> tuple[str, str]:
        if isinstance(cmd, m.LoadTest):
            assert gate.wait(10.0)
        return ("prepared", type(cmd).__name__)

    preparer = CommandPreparer(prepare, lambda cmd, reply, prepared: delivered.append(
        (type(cmd).__name__, prepared)))
    for cmd in (m.LoadTest(spec_json="{}"), m.Start(), m.EStop()):
        preparer.put(cmd, lambda r: None)
    assert delivered == [("EStop", None)]  # delivered by put() itself
    gate.set()
    preparer.stop()
    preparer._thread.join(10.0)
    assert delivered == [("EStop", None), ("LoadTest", ("prepared", "LoadTest")),
                         ("Start", ("prepared", "Start"))]


def test_a_stopped_prefetcher_drops_the_bases_it_has_not_begun():
    """A stopped task's fit bases not begun are dropped: computed anyway, a 3000 s
    window's took seconds of CPU under the next bench suite, and its BLAS call deadlocked
    that suite's fork (OpenBLAS's fork handler against the GIL)."""
    prefetch = BasisPrefetcher()
    freqs = np.linspace(5.0, 300.0, 16)
    prefetch.put([(freqs + 0.001 * i, 40_000, "hann") for i in range(10)])
    prefetch.stop()
    prefetch.join(60.0)
    assert not prefetch._thread.is_alive()
    assert prefetch.computed < 10
