"""Sweep benchmarks (`microvib bench --only sweep`).

- sweep_tracking_us_per_block_b250 / _b10: the tracking filter's work per feedback block
  (the block's fit statistics and the estimate over a 6-cycle window at 20 Hz), us.
- sweep_tracking_us_per_block_b5_5hz: the same at the realtime task's 5-tick blocks over
  the longest window of the sweep presets (6 cycles at 5 Hz: 1200 blocks), us; the
  tracker's cost does not grow with the window's number of blocks (tracking.py).
- sweep_feed_us_per_block_b5 / sweep_feed_max_us_b5: the sweep source's whole feedback
  handling per 5-tick block over the first 20 s of the 5-300 Hz sweep (the tracker, an
  estimate every 50 ms with its window's records, the loop and the safety checks), mean
  and largest call, us (thread CPU time: a busy host's preemption left out).
- sweep_source_us_per_block_b250 / _b10: the sweep source's synthesis of one drive
  block (frequency law, phase, inverse-FRF table lookup, notching), us.
- sweep_rtf: emulated s per wall s of `microvib run sweep-5-300-log --pace fast`
  (identification included, lab start-up excluded); --quick: a 20-40 Hz sweep on x.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from microvib.controller.core.sweep import Sweep, SweepConfig
from microvib.controller.core.tracking import Tracker, block_stats

FS = 5000
QUICK = """
mode = "sweep"
name = "bench-quick"
start_hz = 20.0
end_hz = 40.0
rate_oct_min = 6.0
settle_s = 1.0
profile = [{ axis = "x", breakpoints = [{ freq_hz = 20.0, amp = 1.0 }] }]
"""


def _config() -> SweepConfig:
    grid = np.geomspace(5.0, 300.0, 1100)
    return SweepConfig(
        fs=FS, passes=[(5.0, 300.0)], pass_ticks=177 * FS, log=True, ramp_ticks=FS,
        settle_ticks=FS, grid_hz=grid, h_inv=np.tile(np.eye(6, dtype=complex), (1100, 1, 1)),
        reference=lambda f: np.tile(np.array([1e-2, 0, 0, 0, 0, 0], complex), (len(f), 1)),
        force_limit=lambda f: np.full(len(f), 1.0), jacobian=np.eye(6), stroke_m=1.0,
        speed_m_s=10.0, axes=[0])


def _tracking_us(block: int, n: int) -> float:
    rng = np.random.default_rng(0)
    accel = rng.standard_normal((block, 6))
    phi = 2 * np.pi * 20.0 * np.arange(block) / FS
    c, s = np.cos(phi), np.sin(phi)
    tr = Tracker(10_000)
    t0 = time.perf_counter()
    for b in range(n):
        tr.push(block_stats(b * block, c, s, accel))
        tr.estimate(1500)
    return 1e6 * (time.perf_counter() - t0) / n


def _tracking_5hz_us(n: int) -> float:
    """Per 5-tick block with a window of 6 cycles at 5 Hz (6000 ticks) held."""
    block, window = 5, 6000
    rng = np.random.default_rng(0)
    accel = rng.standard_normal((block, 6))
    tr = Tracker(10_000)
    for b in range(window // block):  # the window filled first: every estimate is full
        phi = 2 * np.pi * 5.0 * (b * block + np.arange(block)) / FS
        tr.push(block_stats(b * block, np.cos(phi), np.sin(phi), accel))
    k0 = window
    phi = 2 * np.pi * 5.0 * (k0 + np.arange(n * block)) / FS  # the phase ahead of the timing
    cos, sin = np.cos(phi).reshape(n, block), np.sin(phi).reshape(n, block)
    t0 = time.perf_counter()
    for b in range(n):
        tr.push(block_stats(k0 + b * block, cos[b], sin[b], accel))
        tr.estimate(window)
    return 1e6 * (time.perf_counter() - t0) / n


def _feed_us(seconds: float) -> tuple[float, float]:
    """(mean, max) thread CPU us of Sweep.feed per 5-tick block, feedback 20 blocks late."""
    block = 5
    sw = Sweep(_config())
    sw.begin(0)
    rng = np.random.default_rng(0)
    out = np.zeros((block, 6))
    pending: list[tuple[int, np.ndarray]] = []
    costs = []
    for k0 in range(0, round(seconds * FS), block):
        out[:] = 0.0
        sw.add(k0, out)
        pending.append((k0, out + 1e-5 * rng.standard_normal((block, 6))))
        if len(pending) > 20:
            k, accel = pending.pop(0)
            t0 = time.thread_time()
            sw.feed(k, accel)
            costs.append(time.thread_time() - t0)
    c = 1e6 * np.array(costs)
    return float(c.mean()), float(c.max())


def _source_us(block: int, n: int) -> float:
    sw = Sweep(_config())
    sw.begin(0)
    out = np.zeros((block, 6))
    k0 = 3 * FS  # inside the pass
    t0 = time.perf_counter()
    for b in range(n):
        out[:] = 0.0
        sw.add(k0 + b * block, out)
    return 1e6 * (time.perf_counter() - t0) / n


def _rtf(quick: bool) -> float:
    with tempfile.TemporaryDirectory(prefix="microvib-bench-sweep-") as tmp:
        spec = "sweep-5-300-log"
        if quick:
            (Path(tmp) / "q.toml").write_text(QUICK)
            spec = "q.toml"
        subprocess.run([sys.executable, "-m", "microvib.cli", "run", spec, "--pace", "fast",
                        "--json", "r.json", "--quiet"], cwd=tmp, capture_output=True,
                       timeout=3600, check=False)
        doc = json.loads((Path(tmp) / "r.json").read_text())
    timing = doc["timing"]
    return float(timing["emulated_s"]) / max(float(timing["wall_s"]), 1e-9)


def run_bench(quick: bool) -> dict[str, float]:
    n = 200 if quick else 2000
    feed = _feed_us(5.0 if quick else 20.0)
    return {
        "sweep_tracking_us_per_block_b250": _tracking_us(250, n),
        "sweep_tracking_us_per_block_b10": _tracking_us(10, n),
        "sweep_tracking_us_per_block_b5_5hz": _tracking_5hz_us(n),
        "sweep_feed_us_per_block_b5": feed[0],
        "sweep_feed_max_us_b5": feed[1],
        "sweep_source_us_per_block_b250": _source_us(250, n),
        "sweep_source_us_per_block_b10": _source_us(10, n),
        "sweep_rtf": _rtf(quick),
    }
