"""Sweep benchmarks (`microvib bench --only sweep`).

- sweep_tracking_us_per_block_b250 / _b10: the tracking filter's work per feedback block
  (the block's fit statistics and the estimate over a 6-cycle window at 20 Hz), us.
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
    return {
        "sweep_tracking_us_per_block_b250": _tracking_us(250, n),
        "sweep_tracking_us_per_block_b10": _tracking_us(10, n),
        "sweep_source_us_per_block_b250": _source_us(250, n),
        "sweep_source_us_per_block_b10": _source_us(10, n),
        "sweep_rtf": _rtf(quick),
    }
