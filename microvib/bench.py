"""`microvib bench [--json] [--quick] [--only PREFIX,...]`: the benchmark harness.

Each part contributes a `run_bench(quick) -> dict[str, float]` (plant, DAQ, controller,
and the whole-lab pipeline here). Benchmarks print numbers; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable

SUITES: dict[str, str] = {
    "plant": "microvib.plant_sim.bench",
    "daq": "microvib.daq.bench",
    "controller": "microvib.controller.bench",
    "task": "microvib.bench_task",
    "ident": "microvib.bench_ident",
    "ui": "microvib.master_ui.bench",
    "transport": "microvib.bench_transport",
    "pipeline": "microvib.bench_pipeline",
    "ads": "microvib.bench_ads",
    "sweep": "microvib.bench_sweep",
    "soak": "microvib.bench_soak",
}


def _suite(module: str) -> Callable[[bool], dict[str, float]] | None:
    try:
        return importlib.import_module(module).run_bench
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            return None  # that part has no benchmark yet
        raise


def command(name: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="microvib bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="shorter runs (less precise)")
    p.add_argument("--only", default="", help="comma-separated suites: " + ",".join(SUITES)
                   + " (default: all but soak)")
    args = p.parse_args(argv)
    # The soak (30 emulated minutes) runs only when asked for: --only soak.
    chosen = [s for s in args.only.split(",") if s] or [s for s in SUITES if s != "soak"]
    unknown = set(chosen) - set(SUITES)
    if unknown:
        print(f"microvib bench: unknown suite(s) {sorted(unknown)}", file=sys.stderr)
        return 2
    results: dict[str, float] = {}
    for suite in chosen:
        run = _suite(SUITES[suite])
        if run is None:
            continue
        t0 = time.perf_counter()
        got = run(args.quick)
        results.update(got)
        if not args.json:
            for key, value in got.items():
                print(f"{key:40s} {value:14.4g}")
            print(f"  ({suite}: {time.perf_counter() - t0:.1f} s)", flush=True)
    if args.json:
        print(json.dumps(results, sort_keys=True))
    return 0
