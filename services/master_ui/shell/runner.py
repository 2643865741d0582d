"""Drive tests through a running lab: load, identify, start, wait, collect (no printing).

`TestRunner` runs one TestSpec after another on a controller (reset between them) and
returns an `Outcome` per test: final state, results, identification and emulated times.
Waiting is bounded by a stall timeout: while the controller is busy its tick counter must
advance, else the run is declared stuck.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from microvib.master_ui.shell.client import TERMINAL, CommandError, ControllerClient, Follower
from microvib.proto import messages as m
from microvib.proto.testspec import TestSpec


class RunStuck(TimeoutError):
    """The controller stopped making progress (or never answered)."""


@dataclass
class Outcome:
    """How one test ended. Times in s; k in ticks."""

    spec: TestSpec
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

    @property
    def completed(self) -> bool:
        return self.state == "DONE" and self.results is not None


ProgressFn = Callable[[m.ControllerStatus], None]


@dataclass
class TestRunner:
    """Runs specs on one controller. stall_s: max wall time without tick progress."""

    __test__ = False

    client: ControllerClient
    follower: Follower
    identify: str | None = None
    iterations: int | None = None
    stall_s: float = 30.0
    max_wait_s: float = 3600.0
    on_progress: ProgressFn | None = None
    recording_of: Callable[[str], str] | None = None

    def wait_ready(self, timeout_s: float = 30.0) -> m.ControllerStatus:
        """Wait until the controller runs with its outputs enabled (runtime RUN, I/O OP):
        it has the plant's description and valid feedback flows."""
        def ready() -> m.ControllerStatus | None:
            st = self.follower.status
            ok = st is not None and st.runtime_state == "RUN" and st.io_state == "OP"
            return st if ok else None

        return self.follower.wait_for(ready, timeout_s, "the controller to be ready "
                                      "(runtime RUN, I/O OP)")

    def run(self, spec: TestSpec) -> Outcome:
        out = Outcome(spec=spec, ident_method=self.identify or spec.identification.method)
        status = self.wait_ready()
        if status.sequencer_state in ("ABORTED", "FAULT"):
            self.client.must(m.Reset(schema=m.SCHEMA_VERSION))
        k_start = self._k()
        mark = self.follower.mark()
        self.client.must(m.LoadTest(schema=m.SCHEMA_VERSION, spec_json=spec.model_dump_json()))
        k_ident = self._k()
        self.client.must(m.Identify(schema=m.SCHEMA_VERSION,
                                    method=out.ident_method))  # type: ignore[arg-type]
        st = self._wait({"READY", *TERMINAL}, mark, "identification")
        out.frf = self.follower.latest_frf(mark)
        out.ident_emulated_s = (out.frf.emulated_s if out.frf and out.frf.emulated_s
                                else (st.k - k_ident) * m.TICK_S)
        if st.sequencer_state == "READY":
            run_mark = self.follower.mark()
            reply = self.client.must(m.Start(schema=m.SCHEMA_VERSION,
                                             iterations=self.iterations))
            out.run_uid = str(reply.data.get("run_uid", ""))
            st = self._wait(TERMINAL, run_mark, "the run")
            out.results = self._final_results(run_mark, st)
        out.state = st.sequencer_state
        out.reason = st.fault_cause or self._stop_reason(mark)
        out.emulated_s = (st.k - k_start) * m.TICK_S
        out.events = self.follower.events_after(mark)
        if out.results is not None:
            out.run_uid = out.results.run_uid
        if self.recording_of is not None and out.run_uid:
            out.recording = self.recording_of(out.run_uid)
        return out

    def _k(self) -> int:
        st = self.follower.status
        return st.k if st is not None else 0

    def _stop_reason(self, mark: int) -> str:
        doc = self.follower.run_doc("stop", mark)
        return doc.reason if doc is not None else ""

    def _final_results(self, mark: int, st: m.ControllerStatus) -> m.ResultsMsg | None:
        if st.sequencer_state != "DONE":
            return self.follower.final_results(mark)
        try:  # published at the end of the dwell, so normally already here
            return self.follower.wait_for(lambda: self.follower.final_results(mark), 5.0,
                                          "the final results")
        except TimeoutError:
            return None

    def _wait(self, states: set[str] | frozenset[str], after: int, what: str
              ) -> m.ControllerStatus:
        """Wait for a state in `states`, reporting progress; fail when the tick counter stands
        still for stall_s (in fast pacing an idle controller holds its clock) or after
        max_wait_s in all."""
        started = last_change = time.monotonic()
        last_k = -1
        while True:
            try:
                return self.follower.wait_status(states, after, timeout_s=0.25)
            except TimeoutError:
                pass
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
