"""State tables and transition(): legal moves give events, illegal ones raise."""

import pytest

from microvib.controller.core.states import (
    IO_TABLE,
    RUNTIME_TABLE,
    SEQ_TABLE,
    IllegalTransition,
    Io,
    Runtime,
    Seq,
    is_active,
    transition,
)


def test_every_state_has_a_row():
    assert set(RUNTIME_TABLE) == set(Runtime)
    assert set(IO_TABLE) == set(Io)
    assert set(SEQ_TABLE) == set(Seq)


@pytest.mark.parametrize("a,b", [(Runtime.CONFIG, Runtime.RUN), (Io.INIT, Io.PREOP),
                                 (Io.PREOP, Io.SAFEOP), (Io.SAFEOP, Io.OP),
                                 (Seq.IDLE, Seq.IDENTIFYING), (Seq.READY, Seq.RAMP_UP),
                                 (Seq.RUNNING, Seq.RAMP_DOWN), (Seq.RAMP_DOWN, Seq.ABORTED),
                                 (Seq.FAULT, Seq.IDLE)])
def test_legal_moves_emit_an_event(a, b):
    ev = transition(a, b, 123, "why")
    assert ev.k == 123 and ev.data["from"] == a.value and ev.data["to"] == b.value
    assert "why" in ev.message


@pytest.mark.parametrize("a,b", [(Io.INIT, Io.OP), (Io.PREOP, Io.OP), (Seq.IDLE, Seq.RUNNING),
                                 (Seq.FAULT, Seq.RAMP_UP), (Seq.ABORTED, Seq.RAMP_UP),
                                 (Seq.IDLE, Seq.DONE), (Seq.RUNNING, Seq.IDLE),
                                 (Seq.FAULT, Seq.DONE)])
def test_illegal_moves_raise(a, b):
    with pytest.raises(IllegalTransition, match=f"{a.value} -> {b.value}"):
        transition(a, b, 0)


def test_fault_is_latched_until_reset():
    # FAULT leads only to the states Reset chooses (IDLE/READY), never to motion
    assert SEQ_TABLE[Seq.FAULT] == {Seq.IDLE, Seq.READY}
    assert not any(is_active(s) for s in SEQ_TABLE[Seq.FAULT])
    # every active state can fault
    for s in Seq:
        if is_active(s):
            assert Seq.FAULT in SEQ_TABLE[s]
