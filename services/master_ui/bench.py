"""master_ui benchmarks: editor validation, live-frame reduction, report rendering and, when
not quick, `microvib run paper-table5 --pace fast` end to end (process start-up excluded),
through the router and with direct links (`_direct`, `microvib run --direct`).

`run_bench(quick)` returns a dict of numbers; `microvib bench` collects it."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from microvib.master_ui.core.live import envelope, reduce_spectrum
from microvib.master_ui.core.validation import FrfTable, validate
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests


def _timed(fn, n: int) -> float:
    """Mean wall time of fn() in ms over n calls."""
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e3


def _plant_info() -> m.PlantInfo:
    ch = [m.ChannelInfo(name="A", position_m=[0.0, 0.0, 0.0], direction=[1.0, 0.0, 0.0],
                        sensitivity_v_per_m_s2=0.1, range_v=10.0, bits=24)]
    return m.PlantInfo(rig="bench", kind="sim", tick_rate_hz=5000,
                       channels=ch, limits=m.LegLimits(peak_force_n=45.0,
                                                       continuous_force_n=16.0,
                                                       stroke_m=0.002, max_speed_m_s=0.05),
                       jacobian=m.pack_matrix(np.eye(6)), band_hz=[5.0, 300.0], watchdog_s=0.1)


def _e2e_table5(suffix: str = "", *extra: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="microvib-bench-ui-") as tmp:
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "microvib.cli", "run", "paper-table5",
                              "--pace", "fast", "--quiet", "--json", "r.json", *extra],
                             cwd=tmp, capture_output=True, text=True, timeout=600)
        total = time.perf_counter() - t0
        if out.returncode not in (0, 1):
            return {f"e2e_table5{suffix}_exit_code": float(out.returncode)}
        doc = json.loads((Path(tmp) / "r.json").read_text())
    t = doc["timing"]
    return {f"e2e_rtf_table5{suffix}": t["emulated_s"] / t["wall_s"],
            f"e2e_table5{suffix}_wall_s": t["wall_s"],
            f"e2e_table5{suffix}_emulated_s": t["emulated_s"],
            f"e2e_table5{suffix}_total_s": total,
            f"e2e_table5{suffix}_max_err_pct": max(abs(x["error_pct"]) for x in doc["lines"])}


def run_bench(quick: bool = False) -> dict[str, float]:
    spec = load_tests("paper-table5")[0].model_dump(mode="json")
    rng = np.random.default_rng(0)
    h = rng.normal(size=(3, 6, 6)) + 1j * rng.normal(size=(3, 6, 6)) + 5 * np.eye(6)
    frf = FrfTable(freqs_hz=np.array([20.0, 150.0, 300.0]), h=h)
    info = _plant_info()
    t = np.arange(5000) / 5000.0
    y = np.column_stack([np.sin(2 * np.pi * f * t) for f in (20, 150, 300, 20, 150, 300)])
    amp = np.abs(rng.normal(size=(4097, 6)))
    n = 20 if quick else 200
    out = {
        "ui_validate_table5_ms": _timed(lambda: validate(spec, info, frf), n),
        "ui_envelope_5000x6_ms": _timed(lambda: envelope(y, 800), n),
        "ui_spectrum_reduce_ms": _timed(lambda: reduce_spectrum(0.61, amp, 360.0, 800), n),
    }
    if not quick:
        out.update(_e2e_table5())
        out.update(_e2e_table5("_direct", "--direct"))  # block path without the router's hop
    return out


if __name__ == "__main__":
    print(json.dumps(run_bench(quick="--quick" in sys.argv), indent=2))
