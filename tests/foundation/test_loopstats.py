"""Block-handler statistics (proto/loopstats.py): execution and exceeds for every block,
arrival lateness for realtime blocks against the fastest transit, re-anchored when the
controller slips its deadlines or another controller session begins."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.proto.loopstats import BlockLoopStats

B, FS = 10, 5000


def test_fast_blocks_have_execution_and_exceeds_but_no_lateness() -> None:
    st = BlockLoopStats()
    for n in range(100):  # 2 ms blocks, one took 3 ms: an exceed
        st.record(n * B, B, arrival_s=0.001 * n, exec_s=0.003 if n == 40 else 2e-4,
                  realtime=False)
    info = st.info()
    assert info.cycle_count == 100 and info.exceed_count == 1
    assert info.max_exec_us == pytest.approx(3000.0) and info.last_exec_us == pytest.approx(200)
    assert info.lateness_p99_us == 0.0 and info.lateness_max_us == 0.0


def test_realtime_lateness_is_measured_against_the_fastest_transit() -> None:
    rng = np.random.default_rng(3)
    st = BlockLoopStats()
    jitter = rng.exponential(50e-6, size=2000)  # a transit of 700 us plus jitter
    for n, j in enumerate(jitter):
        st.record(n * B, B, arrival_s=12.0 + n * B / FS + 700e-6 + j, exec_s=1e-4,
                  realtime=True, session=5)
    info = st.info()
    late = (jitter - np.minimum.accumulate(jitter)) * 1e6  # what an ideal observer sees
    assert info.lateness_p99_us == pytest.approx(np.percentile(late, 99), rel=0.02)
    assert info.lateness_max_us == pytest.approx(late.max(), rel=1e-6)
    assert info.slip_count == 0


def test_a_slip_and_a_new_session_re_anchor() -> None:
    st = BlockLoopStats(slip_s=0.02)
    t = 0.0
    for n in range(100):
        st.record(n * B, B, t + n * B / FS, 1e-4, realtime=True, session=1)
    # the controller stalled 80 ms and moved its deadlines on: every later block is
    # 80 ms "later" against the old anchor; one slip, then on time again
    for n in range(100, 200):
        st.record(n * B, B, t + n * B / FS + 0.08, 1e-4, realtime=True, session=1)
    info = st.info()
    assert info.slip_count == 1 and info.lateness_max_us == pytest.approx(80_000, rel=1e-6)
    assert info.lateness_p99_us < 1.0  # one block of 200 was late, p99 is on time
    # another controller session counts from its own tick 0: no lateness from that
    st.record(0, B, t + 100.0, 1e-4, realtime=True, session=2)
    st.record(B, B, t + 100.0 + B / FS, 1e-4, realtime=True, session=2)
    assert st.info().slip_count == 1
