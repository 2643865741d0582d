"""The PLC task's cost per block as the test grows (`microvib bench --only task`).

The PLC (core, in-process, no transport) drives L incommensurate lines for a dwell with a
monitor window per second and one result window over the dwell, as a line test does, fed
back by the passthrough plant. Only the PLC's own calls (drive and feedback) are timed, in
CPU time of the thread (what the block costs; a loaded host's preemption is the realtime
bench's and the doctor's business).

- task_us_per_block_b250_lines{1,8,64}: mean us per 250-tick block in the dwell;
- task_max_block_us_b5_lines32_dwell3000: the longest 5-tick (1 ms) block of a real line
  test of 32 lines and a 3000 s dwell (LoadTest, LoadFrf, Start), over its ramp, settle
  and the dwell's first seconds: the scheduling of the dwell and the first completed
  windows included; task_blocks_over_period_b5_lines32_dwell3000 counts blocks longer than
  their 1 ms; the same keys with b10 and b25 (the realtime default, 5 ms blocks).
"""

from __future__ import annotations

import json
import time

import numpy as np

from microvib.bench_ident import SimLoop
from microvib.controller.core import kernels
from microvib.controller.core.engine import Plan, Segment, Wait, Window
from microvib.controller.core.frf import Frf
from microvib.controller.shell.prefetch import BasisPrefetcher
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import messages as m
from microvib.proto.states import Seq

FS = m.TICK_RATE_HZ


def _lines_hz(n: int) -> np.ndarray:
    """n incommensurate lines over the band (golden-ratio spacing, 4 decimals)."""
    return np.round(5.0 + (np.arange(1, n + 1) * 0.6180339887 % 1.0) * 290.0, 4)


def _dwell_plan(freqs_hz: np.ndarray, dwell_s: float) -> Plan:
    """One segment of L lines (small forces on every leg) held for dwell_s, a monitor
    window each second and a result window over the whole dwell, as a line test's."""
    dwell = round(dwell_s * FS)
    coeffs = np.full((len(freqs_hz), 6), 0.05 / max(len(freqs_hz), 1), complex)
    windows = [Window(k, FS, freqs_hz, "monitor") for k in range(0, dwell - FS + 1, FS)]
    windows.append(Window(0, dwell, freqs_hz, "result"))
    handles = yield Segment(freqs_hz, coeffs, blend=FS // 10, hold=dwell, windows=windows)
    yield Wait(handles[-1:])


def _timed_blocks(n_lines: int, block: int, dwell_s: float, n_blocks: int) -> np.ndarray:
    """Per-block wall time, us, of the PLC's drive + feedback over n_blocks blocks."""
    loop = SimLoop(load_rig(None), kind="passthrough", block=block)
    plc = loop.plc
    plc.engine.start(_dwell_plan(_lines_hz(n_lines), dwell_s), loop.k)
    return _run_timed(loop, n_blocks)


def _run_timed(loop: SimLoop, n_blocks: int) -> np.ndarray:
    """n_blocks of the loop; per block the CPU us of the PLC's drive + feedback. A block
    period of wall time passes per block and the fit bases are computed ahead on a thread,
    as in the controller's task."""
    plc, block = loop.plc, loop.block
    prefetch = BasisPrefetcher()
    times = np.zeros(n_blocks)
    for i in range(n_blocks):
        t0 = time.thread_time()
        plc.drive(loop.k, loop.out)
        spent = time.thread_time() - t0
        prefetch.put(plc.take_basis_requests())
        time.sleep(block / FS)
        loop.plant.step_block(loop.k, loop.out, loop.volts, loop.fapp)
        loop.inflight.append((loop.k, loop.plant.accel_true[:block].copy()))
        loop.k += block
        if len(loop.inflight) >= loop.window:
            k0, accel = loop.inflight.popleft()
            t0 = time.thread_time()
            plc.feedback(k0, accel, True)
            spent += time.thread_time() - t0
        times[i] = spent * 1e6
    prefetch.stop()
    prefetch.join()  # before the next suite: its CPU, and its labs' forks (the join says)
    return times


def _line_test_blocks(n_lines: int, dwell_s: float, run_s: float, block: int = 5
                      ) -> np.ndarray:
    """Per-block CPU us of the PLC over the first run_s of a real line test (ramp, settle,
    the dwell's start) of n_lines lines and a dwell of dwell_s, on the passthrough plant
    with its exact FRF loaded (no identification)."""
    loop = SimLoop(load_rig(None), kind="passthrough", block=block)
    plc = loop.plc
    freqs = _lines_hz(n_lines)
    spec = {"name": f"bench{n_lines}", "dwell_s": dwell_s, "ramp_s": 1.0, "settle_s": 1.0,
            "lines": [{"freq_hz": float(f), "x_mg": 0.05, "rz_mrad_s2": 2.0} for f in freqs]}
    gain = loop.plant._pass_gain
    frf = Frf(freqs, np.repeat(gain[None].astype(complex), len(freqs), axis=0), "model")
    for cmd in (m.LoadTest(spec_json=json.dumps(spec)), m.LoadFrf(frf=frf.to_msg("bench")),
                m.Start()):
        reply = loop.command(cmd)
        if not reply.ok:
            raise RuntimeError(f"bench line test: {reply.error}")
    times = _run_timed(loop, round(run_s * FS / block))
    if plc.seq != Seq.RUNNING:
        raise RuntimeError(f"bench line test not in its dwell: {plc.seq} {plc.fault_cause}")
    return times


def run_bench(quick: bool = False) -> dict[str, float]:
    kernels.warm_up()  # as the controller does before its first block
    out: dict[str, float] = {}
    seconds = 4.0 if quick else 20.0
    n = round(seconds * FS / 250)
    for lines in (1, 8, 64):
        t = _timed_blocks(lines, 250, dwell_s=seconds + 5.0, n_blocks=n)
        out[f"task_us_per_block_b250_lines{lines}"] = float(np.mean(t[n // 5:]))
    for block in (5, 10, 25):  # B = 25 (a 5 ms task) is the realtime default
        t = _line_test_blocks(32, dwell_s=3000.0, run_s=5.0 if quick else 15.0, block=block)
        period_us = block / FS * 1e6
        out[f"task_max_block_us_b{block}_lines32_dwell3000"] = float(t.max())
        out[f"task_blocks_over_period_b{block}_lines32_dwell3000"] = \
            float(np.sum(t > period_us))
        out[f"task_us_per_block_b{block}_lines32_dwell3000"] = float(np.median(t))
    return out
