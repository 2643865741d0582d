"""A client of the controller: commands on controller/cmd, and what the controller publishes.

`ControllerClient` sends each command as an encoded `proto.messages.Command` to the
controller's queryable and returns its `CmdReply`. `Follower` subscribes to the controller's
status, events, run documents, FRFs and results and lets a caller wait (bounded by wall-clock
timeouts) for states, run documents and final results. Callbacks only store and notify; they
never block the Zenoh threads.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.keys import Keys
from microvib.proto.states import Seq
from microvib.proto.transport import Link

READ_ONLY = (m.GetStatus, m.GetFrf, m.CheckTest)


class CommandError(RuntimeError):
    """The controller refused a command (or did not answer); `reply` holds its answer."""

    def __init__(self, what: str, reply: m.CmdReply | None) -> None:
        why = reply.error if reply is not None else "no reply"
        where = f" [{reply.field}]" if reply is not None and reply.field else ""
        super().__init__(f"{what}: {why}{where}")
        self.reply = reply


class ControllerClient:
    """Commands to one rig's controller. Thread-safe (each call is one Zenoh query)."""

    def __init__(self, session: zenoh.Session, keys: Keys, timeout_s: float = 10.0) -> None:
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self._encoder = Codec(m.Command)
        self._reply_codec: Codec[m.CmdReply] = Codec(m.CmdReply)
        self.sent = 0  # commands that can change state (the UI shows it: tests check it)
        self.queries = 0  # read-only commands (status, FRF, check)

    def send(self, cmd: Any, timeout_s: float | None = None) -> m.CmdReply:
        """Send one command and return the controller's reply.

        TimeoutError when nobody answers; a reply that cannot be decoded becomes an
        ok=False reply naming the problem (never an exception from the wire).
        """
        timeout = self.timeout_s if timeout_s is None else timeout_s
        payload = self._encoder.encode(cmd)
        if isinstance(cmd, READ_ONLY):
            self.queries += 1
        else:
            self.sent += 1
        for reply in self.session.get(self.keys.controller_cmd, payload=payload,
                                      timeout=timeout):
            if reply.ok is None:
                err = reply.err.payload.to_bytes() if reply.err is not None else b""
                return m.CmdReply(ok=False, error=f"error reply: {err!r}")
            try:
                return self._reply_codec.decode(reply.ok.payload.to_bytes())
            except ProtoError as exc:
                return m.CmdReply(ok=False, error=f"undecodable reply: {exc}")
        raise TimeoutError(f"{self.keys.controller_cmd}: no reply within {timeout} s "
                           "(is the controller running?)")

    def must(self, cmd: Any, timeout_s: float | None = None) -> m.CmdReply:
        """send(), raising CommandError when the controller refuses."""
        reply = self.send(cmd, timeout_s)
        if not reply.ok:
            raise CommandError(type(cmd).__name__, reply)
        return reply

    # convenience wrappers
    def load_test(self, spec_json: str) -> m.CmdReply:
        return self.send(m.LoadTest(spec_json=spec_json))

    def identify(self, method: str = "stepped") -> m.CmdReply:
        return self.send(m.Identify(method=method))  # type: ignore[arg-type]

    def start(self, iterations: int | None = None) -> m.CmdReply:
        return self.send(m.Start(iterations=iterations))

    def stop(self) -> m.CmdReply:
        return self.send(m.Stop())

    def abort(self, reason: str = "operator abort") -> m.CmdReply:
        return self.send(m.Abort(reason=reason))

    def estop(self) -> m.CmdReply:
        return self.send(m.EStop())

    def reset(self) -> m.CmdReply:
        return self.send(m.Reset())

    def status(self) -> m.CmdReply:
        return self.send(m.GetStatus())

    def get_frf(self) -> m.CmdReply:
        return self.send(m.GetFrf())


class Follower:
    """Follows one controller's publications; wait_* calls block with timeouts.

    Every status, run document and result is numbered as it arrives (`seq`), so a caller
    can wait for something that arrives after a point it marked (`mark()`), never for a
    stale message from before its command.
    """

    def __init__(self, link: Link, keep_events: int = 2000) -> None:
        self.link = link
        self._cond = threading.Condition()
        self.seq = 0
        self.status: m.ControllerStatus | None = None
        self.status_seq = 0
        self.events: deque[tuple[int, m.Event]] = deque(maxlen=keep_events)
        # bounded: a UI follows a controller for days
        self.run_docs: deque[tuple[int, m.RunDoc]] = deque(maxlen=1000)
        self.results: deque[tuple[int, m.ResultsMsg]] = deque(maxlen=1000)
        self.frfs: deque[tuple[int, m.FrfMsg]] = deque(maxlen=20)
        self.listeners: list[Callable[[Any], None]] = []
        keys = link.keys
        self._subs = [
            link.subscribe(keys.controller_status, Codec(m.ControllerStatus), self._on),
            link.subscribe(keys.controller_events, Codec(m.Event), self._on),
            link.subscribe(keys.controller_run, Codec(m.RunDoc), self._on),
            link.subscribe(keys.controller_frf, Codec(m.FrfMsg), self._on),
            link.subscribe(keys.controller_results, Codec(m.ResultsMsg), self._on),
        ]

    def _on(self, msg: Any) -> None:
        with self._cond:
            self.seq += 1
            match msg:
                case m.ControllerStatus():
                    self.status, self.status_seq = msg, self.seq
                case m.Event():
                    self.events.append((self.seq, msg))
                case m.RunDoc():
                    self.run_docs.append((self.seq, msg))
                case m.FrfMsg():
                    self.frfs.append((self.seq, msg))
                case m.ResultsMsg():
                    self.results.append((self.seq, msg))
            self._cond.notify_all()
        for fn in self.listeners:
            fn(msg)

    def mark(self) -> int:
        with self._cond:
            return self.seq

    def wait_for(self, predicate: Callable[[], Any], timeout_s: float, what: str) -> Any:
        """Wait until predicate() (called under the lock) returns a truthy value."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
                self._cond.wait(min(left, 0.5))

    def wait_status(self, states: Iterable[Seq], after: int, timeout_s: float
                    ) -> m.ControllerStatus:
        """The first status received after mark `after` whose sequencer state is in states."""
        wanted = frozenset(states)

        def ok() -> m.ControllerStatus | None:
            st = self.status
            if st is not None and self.status_seq > after and st.sequencer_state in wanted:
                return st
            return None

        return self.wait_for(ok, timeout_s, f"controller state in {sorted(wanted)}")

    def latest_frf(self, after: int = 0) -> m.FrfMsg | None:
        with self._cond:
            for seq, msg in reversed(self.frfs):
                if seq > after:
                    return msg
        return None

    def final_results(self, after: int) -> m.ResultsMsg | None:
        """The last final ResultsMsg received after mark `after`."""
        with self._cond:
            for seq, msg in reversed(self.results):
                if seq > after and msg.final:
                    return msg
        return None

    def events_after(self, after: int) -> list[m.Event]:
        with self._cond:
            return [e for s, e in self.events if s > after]

    def run_doc(self, kind: str, after: int) -> m.RunDoc | None:
        with self._cond:
            for seq, doc in self.run_docs:
                if seq > after and doc.kind == kind:
                    return doc
        return None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
