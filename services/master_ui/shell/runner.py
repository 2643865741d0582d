"""Drive tests through a running lab: check, load, identify, start, wait, collect (no
printing). `check` asks the controller (CheckTest) before anything moves; a refusal names
every predicted limit violation.

`TestRunner` runs one TestSpec after another on a controller and returns an `Outcome` per
test: how it ended, results, FRF, identification and emulated times. The end of each phase
is the controller's stop document for the run uid its command reply named, so a status
from before the command can never be mistaken for its end. Waiting is bounded: while the
controller works its tick counter must advance (stall_s), and max_wait_s bounds the rest.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from microvib.master_ui.shell.client import CommandError, ControllerClient, Follower
from microvib.proto import messages as m
from microvib.proto.states import FAILED, Io, Runtime, Seq
from microvib.proto.sweepspec import AnySpec

END_STATE = {"success": Seq.DONE, "abort": Seq.ABORTED, "fault": Seq.FAULT}


class RunStuck(TimeoutError):
    """The controller stopped making progress (or never answered)."""


class FaultLatched(RuntimeError):
    """The controller is in FAULT and the runner was not asked to Reset it."""


@dataclass
class Outcome:
    """How one test ended. Times in s."""

    spec: AnySpec
    state: str = ""
    reason: str = ""
    results: m.ResultsMsg | None = None
    frf: m.FrfMsg | None = None
    run_uid: str = ""
    ident_method: str = ""
    ident_emulated_s: float = 0.0
    emulated_s: float = 0.0
    recording: str = ""
    events: list[m.Event] = field(default_factory=list)
    violations: list[dict[str, Any]] = field(default_factory=list)  # a refusal's, each
    frf_fill: list[dict[str, Any]] = field(default_factory=list)  # per test line (Start)
    task: m.TaskInfo | None = None  # the controller's task statistics at the run's end
    pace: str = ""  # the controller's pacing

    @property
    def completed(self) -> bool:
        return self.state == Seq.DONE and self.results is not None


ProgressFn = Callable[[m.ControllerStatus], None]


@dataclass
class TestRunner:
    """Runs specs on one controller. stall_s: max wall time without tick progress."""

    __test__ = False

    client: ControllerClient
    follower: Follower
    identify: str | None = None
    iterations: int | None = None
    frf: m.FrfMsg | None = None  # drive from this FRF (LoadFrf) instead of identifying
    stall_s: float = 30.0
    max_wait_s: float = 3600.0
    on_progress: ProgressFn | None = None
    recording_of: Callable[[str], str] | None = None
    health: Callable[[], None] | None = None  # raises when a lab process died
    reset_faults: bool = False  # Reset a latched FAULT before a test (--reset-faults)
    say: Callable[[str], None] | None = None  # what the runner waits for, for the operator

    def wait_ready(self, timeout_s: float = 30.0) -> m.ControllerStatus:
        """Wait until the controller runs with its outputs enabled (runtime RUN, I/O OP):
        it has the plant's description and valid feedback flows.

        A latched FAULT (a plant or DAQ lost before) keeps the I/O from coming up: with
        reset_faults it is Reset first, else this fails at once saying so. ABORTED (an
        earlier test's end) is Reset. While it waits, `say` tells what for."""
        # Asked, not taken from the latest status frame: a Reset just sent may not show yet.
        now = self.client.send(m.GetStatus())
        state, fault_cause = now.state, str(now.data.get("fault_cause", ""))
        if state in FAILED:
            if state == Seq.FAULT and not self.reset_faults:
                cause = fault_cause or "no cause given"
                raise FaultLatched(f"the controller is in FAULT ({cause}): Reset it, or run "
                                   "with --reset-faults")
            cause = f" ({fault_cause})" if fault_cause else ""
            self._say(f"the controller is {Seq(state).value}{cause}: Reset")
            self.client.must(m.Reset())

        def ready() -> m.ControllerStatus | None:
            st = self.follower.status
            ok = st is not None and st.runtime_state == Runtime.RUN and st.io_state == Io.OP
            return st if ok else None

        try:
            return self.follower.wait_for(ready, min(timeout_s, 2.0), "")
        except TimeoutError:
            pass
        self._say(f"waiting for the controller to be ready (runtime RUN, I/O OP): "
                  f"{self._state_text()}")
        try:
            return self.follower.wait_for(ready, max(0.0, timeout_s - 2.0), "")
        except TimeoutError:
            raise TimeoutError(f"timed out after {timeout_s:g} s waiting for the controller "
                               f"to be ready (runtime RUN, I/O OP): {self._state_text()}"
                               ) from None

    def _state_text(self) -> str:
        st = self.follower.status
        if st is None:
            return "no status from the controller yet"
        cause = f", cause {st.fault_cause}" if st.fault_cause else ""
        return (f"runtime {Runtime(st.runtime_state).value}, I/O {Io(st.io_state).value}, "
                f"sequencer {Seq(st.sequencer_state).value}{cause}")

    def _say(self, text: str) -> None:
        if self.say is not None:
            self.say(text)

    def check(self, spec: AnySpec) -> Outcome | None:
        """CheckTest before anything moves: None when the controller accepts the spec,
        else an Outcome in state "REFUSED" with the reason and every violation (the
        controller predicts the drive and the identification from the rig's model)."""
        reply = self.client.send(m.CheckTest(spec_json=spec.model_dump_json()))
        if reply.ok:
            return None
        found = reply.data.get("violations", [])
        return Outcome(spec=spec, state="REFUSED", reason=reply.error,
                       violations=list(found) if isinstance(found, list) else [])

    def run(self, spec: AnySpec) -> Outcome:
        out = Outcome(spec=spec, ident_method=self.identify or spec.identification.method)
        status = self.wait_ready()
        k_start = status.k
        mark = self.follower.mark()
        self.client.must(m.LoadTest(spec_json=spec.model_dump_json()))
        if self.frf is not None:  # a given (e.g. model) FRF: no identification
            self.client.must(m.LoadFrf(frf=self.frf))
            out.frf, out.ident_method = self.frf, self.frf.method
            doc = m.RunDoc(kind="stop", run_uid="", k=k_start, test_name=spec.name,
                           exit_status="success")
        else:
            reply = self._move(m.Identify(method=out.ident_method))  # type: ignore[arg-type]
            ident_uid = str(reply.data.get("run_uid", ""))
            doc = self._wait_end(ident_uid, mark, "identification")
            out.frf = self._frf_of(ident_uid, 5.0 if doc.exit_status == "success" else 0.0)
            out.ident_emulated_s = out.frf.emulated_s if out.frf and out.frf.emulated_s \
                else max(0.0, (doc.k - k_start) * m.TICK_S)
            out.run_uid = ident_uid
        if doc.exit_status == "success":
            reply = self._move(m.Start(iterations=self.iterations))
            out.run_uid = str(reply.data.get("run_uid", ""))
            fill = reply.data.get("frf_fill", [])
            out.frf_fill = list(fill) if isinstance(fill, list) else []
            doc = self._wait_end(out.run_uid, mark, "the run")
            out.results = self._final_results(out.run_uid, doc)
        out.state = END_STATE.get(doc.exit_status, doc.exit_status.upper())
        out.reason = doc.reason
        out.emulated_s = (doc.k - k_start) * m.TICK_S
        out.events = self.follower.events_after(mark)
        st = self.follower.status
        if st is not None:  # whether realtime held: exec times, exceeds, slips of the run
            out.task, out.pace = st.task, st.pace
        if self.recording_of is not None and out.run_uid:
            out.recording = self.recording_of(out.run_uid)
        return out

    def _move(self, cmd: Any, attempts: int = 5) -> m.CmdReply:
        """A command that moves the rig. Refused because the I/O dropped out of OP for a
        moment (feedback stalled on a loaded host in realtime pacing): wait until it is
        back in OP and try again, a few times."""
        for _ in range(attempts - 1):
            reply = self.client.send(cmd)
            if reply.ok or reply.field != "io_state":
                break
            self.wait_ready()
        else:
            reply = self.client.send(cmd)
        if not reply.ok:
            raise CommandError(type(cmd).__name__, reply)
        return reply

    def _frf_of(self, run_uid: str, wait_s: float = 0.0) -> m.FrfMsg | None:
        """The FRF of an identification run; it travels on its own topic, so it may come
        after the run's stop document (wait up to wait_s for it)."""
        def frf() -> m.FrfMsg | None:
            for _, msg in reversed(self.follower.frfs):
                if msg.run_uid == run_uid:
                    return msg
            return None

        with self.follower._cond:
            found = frf()
        if found is not None or wait_s <= 0:
            return found
        try:
            return self.follower.wait_for(frf, wait_s, "the identified FRF")
        except TimeoutError:
            return None

    def _final_results(self, run_uid: str, doc: m.RunDoc) -> m.ResultsMsg | None:
        def final() -> m.ResultsMsg | None:
            for _, msg in reversed(self.follower.results):
                if msg.run_uid == run_uid and msg.final:
                    return msg
            return None

        if doc.exit_status != "success":
            with self.follower._cond:
                return final()
        try:  # published at the end of the dwell, so normally already here
            return self.follower.wait_for(final, 5.0, "the final results")
        except TimeoutError:
            return None

    def _stop_doc(self, run_uid: str, mark: int) -> m.RunDoc | None:
        for seq, doc in self.follower.run_docs:
            if seq > mark and doc.kind == "stop" and doc.run_uid == run_uid:
                return doc
        st = self.follower.status
        if st is not None and self.follower.status_seq > mark and \
                st.sequencer_state == Seq.FAULT:
            # a fault outside any run ends it too (the run may have no stop document)
            return m.RunDoc(kind="stop", run_uid=run_uid, k=st.k, test_name="",
                            exit_status="fault", reason=st.fault_cause)
        return None

    def _wait_end(self, run_uid: str, mark: int, what: str) -> m.RunDoc:
        """The stop document of run_uid, reporting progress; fail when the tick counter
        stands still for stall_s (in fast pacing an idle controller holds its clock) or
        after max_wait_s in all."""
        started = last_change = time.monotonic()
        last_k = -1
        while True:
            try:
                return self.follower.wait_for(lambda: self._stop_doc(run_uid, mark), 0.1,
                                              f"the end of {what}")
            except TimeoutError:
                pass
            if self.health is not None:
                self.health()
            st = self.follower.status
            if st is None:
                continue
            if self.on_progress is not None:
                self.on_progress(st)
            now = time.monotonic()
            if st.k != last_k:
                last_k, last_change = st.k, now
            if now - last_change > self.stall_s:
                raise RunStuck(f"{what}: no progress for {self.stall_s:g} s (state "
                               f"{st.sequencer_state}, k={st.k})")
            if now - started > self.max_wait_s:
                raise RunStuck(f"{what}: not finished after {self.max_wait_s:g} s (state "
                               f"{st.sequencer_state}, k={st.k})")


__all__ = ["CommandError", "Outcome", "RunStuck", "TestRunner"]
