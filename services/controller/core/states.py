"""The PLC's three state machines, each an explicit table and one transition() function.

- Runtime (TwinCAT-like): CONFIG -> RUN (plant configured), RUN <-> STOP.
- IO (EtherCAT-like): INIT -> PREOP (plant described) -> SAFEOP (process data running,
  outputs held at zero) -> OP (valid feedback: outputs reach the plant); back to SAFEOP on
  a lost or invalid measurement (after the ramp down), to INIT on re-configuration.
- Sequencer: IDLE, IDENTIFYING, READY, RAMP_UP, RUNNING, RAMP_DOWN, DONE, ABORTED, FAULT,
  and JOGGING (the maintenance Jog: a sine on one leg, from and back to rest)
  (FAULT latched until Reset).
Illegal moves raise IllegalTransition; legal ones return an Event for the outbox.
"""

from __future__ import annotations

from enum import Enum

from microvib.proto.messages import Event
from microvib.proto.states import ACTIVE, Io, Runtime, Seq

__all__ = ["IllegalTransition", "Io", "Runtime", "Seq", "is_active", "transition"]


RUNTIME_TABLE: dict[Runtime, frozenset[Runtime]] = {
    Runtime.CONFIG: frozenset({Runtime.RUN, Runtime.STOP}),
    Runtime.STOP: frozenset({Runtime.RUN, Runtime.CONFIG}),
    Runtime.RUN: frozenset({Runtime.STOP, Runtime.CONFIG, Runtime.RUN}),
}

IO_TABLE: dict[Io, frozenset[Io]] = {
    Io.INIT: frozenset({Io.PREOP}),
    Io.PREOP: frozenset({Io.SAFEOP, Io.INIT}),
    Io.SAFEOP: frozenset({Io.OP, Io.PREOP, Io.INIT}),
    Io.OP: frozenset({Io.SAFEOP, Io.PREOP, Io.INIT}),
}

SEQ_TABLE: dict[Seq, frozenset[Seq]] = {
    Seq.IDLE: frozenset({Seq.IDENTIFYING, Seq.READY, Seq.JOGGING, Seq.FAULT}),
    Seq.READY: frozenset({Seq.IDENTIFYING, Seq.RAMP_UP, Seq.IDLE, Seq.READY, Seq.JOGGING,
                          Seq.FAULT}),
    # An abort during identification ramps down like one during a test.
    Seq.IDENTIFYING: frozenset({Seq.READY, Seq.IDLE, Seq.RAMP_DOWN, Seq.ABORTED, Seq.FAULT}),
    Seq.RAMP_UP: frozenset({Seq.RUNNING, Seq.RAMP_DOWN, Seq.ABORTED, Seq.FAULT}),
    Seq.RUNNING: frozenset({Seq.RAMP_DOWN, Seq.ABORTED, Seq.FAULT}),
    # Jog (maintenance sine on one leg): from any rest state, back to rest when done.
    Seq.JOGGING: frozenset({Seq.IDLE, Seq.READY, Seq.RAMP_DOWN, Seq.ABORTED, Seq.FAULT}),
    Seq.RAMP_DOWN: frozenset({Seq.DONE, Seq.ABORTED, Seq.FAULT}),
    Seq.DONE: frozenset({Seq.IDLE, Seq.READY, Seq.IDENTIFYING, Seq.RAMP_UP, Seq.JOGGING,
                         Seq.FAULT}),
    Seq.ABORTED: frozenset({Seq.IDLE, Seq.READY, Seq.FAULT}),
    Seq.FAULT: frozenset({Seq.IDLE, Seq.READY}),
}


def is_active(s: Seq) -> bool:
    """True while something may move (identification, a test or a jog)."""
    return s in ACTIVE


class IllegalTransition(RuntimeError):
    """A move the state table does not allow (a bug in the caller, or a refused command)."""


_TABLES = {Runtime: ("runtime", RUNTIME_TABLE), Io: ("io", IO_TABLE), Seq: ("sequencer",
                                                                            SEQ_TABLE)}


def transition(current: Enum, target: Enum, k: int, reason: str = "") -> Event:
    """Check `current -> target` against its table; the Event describing the move.

    Raises IllegalTransition when the table has no such edge.
    """
    machine, table = _TABLES[type(current)]
    if target not in table[current]:  # type: ignore[index]
        raise IllegalTransition(f"{machine}: {current.value} -> {target.value} not allowed")
    msg = f"{machine} {current.value} -> {target.value}" + (f": {reason}" if reason else "")
    severity = "error" if target in (Seq.FAULT, Seq.ABORTED) else "info"
    return Event(k=k, source="controller", kind=f"{machine}_state",
                 message=msg, severity=severity,
                 data={"from": current.value, "to": target.value, "reason": reason})
