"""`microvib cosim [--rig FILE] [--json]`: the paper's Section 3.2 co-simulation.

Eq. (9) leg forces for each line of Table 2 (pre-compensated for the amplifier's lag unless
--no-amplifier-compensation) drive our nonlinear plant and the MuJoCo model; each axis's
amplitude at O is compared with the target. JSON rows also carry `plant_error` and
`mujoco_error` (relative, judged by the rule below). Exit code 0 when every
axis of every line is within 1 % (issue 3's rule), 1 when one is not, 2 on a bad rig or
bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys

from microvib.plant_sim.core.cosim import CosimLine, CosimSettings, run_table2
from microvib.plant_sim.core.rig import RigError
from microvib.plant_sim.rig_file import load_rig
from microvib.proto.arguments import add_rig_file
from microvib.proto.messages import AXES

ENGINES = ("plant", "mujoco")


def _unit(axis: int) -> str:
    return "m/s^2" if axis < 3 else "rad/s^2"


def lines_json(lines: list[CosimLine], tol: float) -> dict:
    """The JSON document: 18 axis-lines, each with target and both engines' amplitudes (SI)
    and their judged relative errors; `pass` is the acceptance verdict."""
    rows = []
    for line in lines:
        for a, axis in enumerate(AXES):
            row = {"freq_hz": line.freq_hz, "axis": axis, "target": float(line.target[a])}
            row.update({name: float(line.measured[name][a]) for name in ENGINES})
            row["unit"] = _unit(a)
            row.update({f"{name}_error": float(line.errors[name][a]) for name in ENGINES})
            rows.append(row)
    worst = {name: max(r[f"{name}_error"] for r in rows) for name in ENGINES}
    return {"lines": rows, "tol": tol, "worst_error": worst,
            "pass": all(w <= tol for w in worst.values())}


def lines_table(doc: dict) -> str:
    """A human table of `lines_json`'s document."""
    head = (f"{'f Hz':>6} {'axis':>4} {'target':>11} {'plant':>11} {'err %':>7} "
            f"{'mujoco':>11} {'err %':>7}  unit")
    comp = "amplifier lag pre-compensated" if doc.get("amplifier_compensated", True) else (
        "bare eq. (9) forces, amplifier lag not compensated")
    out = [f"Co-simulation (paper Section 3.2): eq. (9) forces for Table 2 ({comp})", head,
           "-" * len(head)]
    for r in doc["lines"]:
        out.append(f"{r['freq_hz']:6.0f} {r['axis']:>4} {r['target']:11.4e} {r['plant']:11.4e} "
                   f"{100 * r['plant_error']:7.3f} {r['mujoco']:11.4e} "
                   f"{100 * r['mujoco_error']:7.3f}  {r['unit']}")
    worst = doc["worst_error"]
    verdict = "PASS" if doc["pass"] else "FAIL"
    out.append(f"worst error: plant {100 * worst['plant']:.3f} %, mujoco "
               f"{100 * worst['mujoco']:.3f} % (tolerance {100 * doc['tol']:.1f} %): {verdict}")
    out.append("error: |amplitude - target| / target; axes whose target is under a tenth of "
               "the largest of their kind on the line are judged against that largest")
    return "\n".join(out)


def command(name: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog=f"microvib {name}", description=__doc__.split("\n\n")[0])
    add_rig_file(p)
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--no-amplifier-compensation", action="store_true",
                   help="drive the bare eq. (9) forces, as the paper does (the amplifier's "
                        "lag then costs amplitude: 0.6 %% at 120 Hz on the paper rig)")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return 0 if exc.code == 0 else 2
    try:
        rig = load_rig(args.rig_file)
    except RigError as exc:
        print(f"microvib {name}: {exc}", file=sys.stderr)
        return 2
    settings = CosimSettings()
    compensate = not args.no_amplifier_compensation
    doc = lines_json(run_table2(rig, settings, compensate), settings.tol)
    doc["amplifier_compensated"] = compensate
    print(json.dumps(doc) if args.json else lines_table(doc))
    return 0 if doc["pass"] else 1
