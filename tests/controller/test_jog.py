"""The Jog maintenance procedure: one leg, the requested sine, ramps, back to rest."""

from __future__ import annotations

import numpy as np

from microvib.proto import messages as m
from tests.controller.closedloop import make_loop


def test_jog_drives_one_leg_with_the_requested_sine_and_returns_to_rest() -> None:
    plc, loop = make_loop()
    reply = plc.command(m.Jog(leg=3, freq_hz=20.0, amplitude_n=2.0, duration_s=2.0),
                        loop.k)
    assert reply.ok, reply.error
    assert plc.seq.value == "JOGGING"
    k_start = loop.k
    forces = []
    for _ in range(int(2.5 * 5000 / loop.b)):
        loop.step()
        forces.append(loop.out.copy())
    f = np.concatenate(forces)
    assert np.abs(f[:, [0, 1, 3, 4, 5]]).max() == 0.0, "only leg 3 moves"
    mid = f[int(0.8 * 5000):int(1.2 * 5000), 2]  # steady part: whole periods of 20 Hz
    np.testing.assert_allclose(np.abs(mid).max(), 2.0, rtol=1e-3)
    assert abs(f[-1, 2]) < 1e-9, "ramped back to zero"
    assert plc.seq.value == "IDLE"
    assert loop.k - k_start >= 2.0 * 5000
    docs = [o for o in plc.take_outbox() if isinstance(o, m.RunDoc)]
    assert [d.kind for d in docs] == ["start", "stop"]
    assert docs[1].exit_status == "success"


def test_jog_refuses_a_force_over_the_limit_and_nothing_moves() -> None:
    plc, loop = make_loop()
    limit = plc.info.limits.peak_force_n
    reply = plc.command(m.Jog(leg=1, freq_hz=20.0, amplitude_n=limit * 1.5,
                              duration_s=1.0), loop.k)
    assert not reply.ok and reply.field == "amplitude_n"
    loop.step(10)
    assert np.abs(loop.out).max() == 0.0 and plc.seq.value == "IDLE"


def test_jog_can_be_aborted_and_ramps_down() -> None:
    plc, loop = make_loop()
    assert plc.command(m.Jog(leg=1, freq_hz=20.0, amplitude_n=1.0,
                             duration_s=10.0), loop.k).ok
    loop.step(20)
    assert plc.command(m.Abort(reason="test"), loop.k).ok
    assert loop.run_until(lambda: plc.seq.value == "ABORTED", 2.0)
    loop.step(2)
    assert np.abs(loop.out).max() == 0.0


def test_an_operator_stop_ends_a_jog_ramped_and_successful() -> None:
    plc, loop = make_loop()
    assert plc.command(m.Jog(leg=2, freq_hz=20.0, amplitude_n=1.0,
                             duration_s=600.0), loop.k).ok
    loop.step(20)
    plc.take_outbox()
    reply = plc.command(m.Stop(), loop.k)
    assert reply.ok, reply.error
    k_stop = loop.k
    assert loop.run_until(lambda: plc.seq.value == "IDLE", 2.0), plc.seq
    assert (loop.k - k_stop) / 5000 < 1.0, "ramped within the identification ramp"
    loop.step(2)
    assert np.abs(loop.out).max() == 0.0
    docs = [o for o in plc.take_outbox() if isinstance(o, m.RunDoc)]
    assert [(d.kind, d.exit_status, d.reason) for d in docs] == \
        [("stop", "success", "operator stop")]


def test_a_watchdog_abort_during_identification_ramps_down_to_aborted() -> None:
    plc, loop = make_loop()
    assert plc.command(m.Identify(method="stepped"), loop.k).ok
    loop.step(10)
    loop.drop_feedback = True  # feedback stops: the emulated-time watchdog must trip
    assert loop.run_until(lambda: plc.seq.value in ("ABORTED", "FAULT"), 3.0), plc.seq
    loop.step(2)
    assert np.abs(loop.out).max() == 0.0
    assert "feedback" in plc.fault_cause or "watchdog" in plc.fault_cause
