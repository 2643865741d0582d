"""Controller benchmarks: the PLC task's per-block work (`microvib bench --only controller`).

- lines_estimator_us_per_block_b250: the joint line fit's accumulation of one 250-tick
  feedback block (Table 5: 3 lines, 6 axes) into one open window, us.
- lines_fit_us_per_window: solving a completed window (basis cached), us.
- lines_estimator_us_per_block_b250_8lines: the same accumulation for 8 lines, us.
"""

from __future__ import annotations

import time

import numpy as np

from microvib.controller.core import kernels as K
from microvib.controller.core.engine import Measurement

FS = 5000


def _accumulate_us(freqs: np.ndarray, n_blocks: int, block: int = 250) -> float:
    rng = np.random.default_rng(0)
    accel = rng.standard_normal((block, 6))
    w = Measurement(0, n_blocks * block, freqs, "monitor")
    z, rot = np.zeros(len(freqs), complex), np.zeros(len(freqs), complex)
    K.lsq_block(0, accel, w.f_uhz, w.ka, w.kb, FS * K.UHZ, False, w.proj, w.moments, z, rot)
    t0 = time.perf_counter()
    for b in range(n_blocks):
        K.lsq_block(b * block, accel, w.f_uhz, w.ka, w.kb, FS * K.UHZ, False, w.proj,
                    w.moments, z, rot)
    return 1e6 * (time.perf_counter() - t0) / n_blocks


def _finish_us(freqs: np.ndarray, repeats: int) -> float:
    w = Measurement(0, 10_000, freqs, "monitor")
    w.n = 10_000
    w.finish(FS)  # the basis is computed once per (lines, window) and cached
    t0 = time.perf_counter()
    for _ in range(repeats):
        w.finish(FS)
    return 1e6 * (time.perf_counter() - t0) / repeats


def run_bench(quick: bool) -> dict[str, float]:
    K.warm_up()
    table5 = np.array([20.0, 150.0, 300.0])
    eight = np.array([7.4535, 12.3, 33.0, 47.77, 81.2, 150.0, 211.9, 298.3])
    n = 200 if quick else 2000
    return {
        "lines_estimator_us_per_block_b250": _accumulate_us(table5, n),
        "lines_estimator_us_per_block_b250_8lines": _accumulate_us(eight, n),
        "lines_fit_us_per_window": _finish_us(table5, 50 if quick else 500),
    }
