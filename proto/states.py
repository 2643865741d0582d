"""The controller's states as the contract names them: the runtime (TwinCAT-like), the I/O
(EtherCAT-like) and the sequencer, and the sets every client asks about.

The state tables and their transitions are the controller's (controller/core/states.py);
what a state means to anyone who reads ControllerStatus is defined here, once.
"""

from __future__ import annotations

from enum import StrEnum


class Runtime(StrEnum):
    CONFIG = "CONFIG"
    STOP = "STOP"
    RUN = "RUN"


class Io(StrEnum):
    INIT = "INIT"
    PREOP = "PREOP"
    SAFEOP = "SAFEOP"
    OP = "OP"


class Seq(StrEnum):
    IDLE = "IDLE"
    IDENTIFYING = "IDENTIFYING"
    READY = "READY"
    RAMP_UP = "RAMP_UP"
    RUNNING = "RUNNING"
    JOGGING = "JOGGING"
    RAMP_DOWN = "RAMP_DOWN"
    DONE = "DONE"
    ABORTED = "ABORTED"
    FAULT = "FAULT"


# Something may move: identification, a test (ramps included) or a jog.
ACTIVE: frozenset[Seq] = frozenset({Seq.IDENTIFYING, Seq.RAMP_UP, Seq.RUNNING,
                                    Seq.RAMP_DOWN, Seq.JOGGING})
# A run ended; Reset brings the sequencer back to rest.
ENDED: frozenset[Seq] = frozenset({Seq.DONE, Seq.ABORTED, Seq.FAULT})
# A run ended badly: what a client must clear (Reset) before the next one.
FAILED: frozenset[Seq] = frozenset({Seq.ABORTED, Seq.FAULT})
# At rest with nothing latched: a test can be loaded, identified or started.
AT_REST: frozenset[Seq] = frozenset({Seq.IDLE, Seq.READY, Seq.DONE})


class Presence(StrEnum):
    """A peer service's liveliness token, as the controller's inbox carries it."""

    LOST = "lost"
    BACK = "back"
