"""CLI faces of the plant library: `microvib rig`, `microvib modes`, `microvib frf-model`.

    microvib rig show [--rig FILE]          the rig as TOML (bundled paper rig by default)
    microvib rig check FILE                 validate a rig file
    microvib modes [--rig FILE] [--as-built] [--json]
    microvib frf-model [--rig FILE] [--freqs F1,F2,...] [--continuous] [--as-built] [--json]

Exit codes: 0 success, 1 invalid rig (the message names the field), 2 usage error.
`modes` and `frf-model` use the nominal rig (per-leg spread off) unless --as-built.
JSON: modes -> {"rig", "as_built", "modes": [{"n", "freq_hz", "dominant", "description",
"participation"}]}; frf-model -> {"rig", "as_built", "discrete", "freqs_hz", "axes",
"units", "h_re", "h_im" (n_freq x 6 x 6, DOF i per N on leg j), "abs", "cond"}.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from microvib.plant_sim.core.rig import Rig, RigError, rig_to_toml
from microvib.plant_sim.rig_file import load_rig
from microvib.proto.arguments import add_rig_file
from microvib.proto.messages import AXES

DEFAULT_FREQS_HZ = (5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 200.0, 300.0)
UNITS = ("m/s^2/N",) * 3 + ("rad/s^2/N",) * 3


def _rig(path: str | None, as_built: bool = True) -> Rig:
    rig = load_rig(path)
    if not as_built:
        rig = rig.model_copy(update={"spread": rig.spread.model_copy(update={"enabled": False})})
    return rig


def _rig_cmd(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="microvib rig")
    sub = p.add_subparsers(dest="action", required=True)
    show = sub.add_parser("show", help="print a rig as TOML")
    add_rig_file(show)
    check = sub.add_parser("check", help="validate a rig file")
    check.add_argument("file")
    args = p.parse_args(argv)
    if args.action == "show":
        print(rig_to_toml(load_rig(args.rig_file)), end="")
        return 0
    rig = load_rig(args.file)
    print(f"{args.file}: ok (rig {rig.name!r}, {len(rig.channels())} channels)")
    return 0


def _modes_cmd(argv: list[str]) -> int:
    from microvib.plant_sim.core.modes import modes

    p = argparse.ArgumentParser(prog="microvib modes")
    add_rig_file(p)
    p.add_argument("--as-built", action="store_true", help="include the per-leg spread")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rig = _rig(args.rig_file, args.as_built)
    ms = modes(rig)
    if args.json:
        print(json.dumps({"rig": rig.name, "as_built": args.as_built,
                          "modes": [md.as_dict() for md in ms]}, indent=1))
        return 0
    print(f"rig {rig.name}: natural modes of the linearisation at home")
    print(f"{'order':>5}  {'freq (Hz)':>10}  dominant  description")
    for md in ms:
        print(f"{md.n:>5}  {md.freq_hz:>10.4f}  {md.dominant:<8}  {md.description}")
    return 0


def _freqs(text: str | None) -> np.ndarray:
    if not text:
        return np.array(DEFAULT_FREQS_HZ)
    try:
        f = np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise SystemExit(f"microvib frf-model: --freqs {text!r}: expected numbers "
                         "separated by commas") from None
    if f.size == 0 or np.any(f <= 0) or np.any(f >= 2500):
        raise SystemExit("microvib frf-model: --freqs: each frequency in (0, 2500) Hz")
    return f


def _frf_cmd(argv: list[str]) -> int:
    from microvib.plant_sim.core.linear import frf_model

    p = argparse.ArgumentParser(prog="microvib frf-model")
    add_rig_file(p)
    p.add_argument("--freqs", help="comma-separated frequencies, Hz")
    p.add_argument("--continuous", action="store_true",
                   help="continuous-time H(j w) instead of the sampled (ZOH) rig")
    p.add_argument("--as-built", action="store_true", help="include the per-leg spread")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    try:
        freqs = _freqs(args.freqs)
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 2
    rig = _rig(args.rig_file, args.as_built)
    h = frf_model(rig, freqs, continuous=args.continuous)
    cond = [float(np.linalg.cond(hf)) for hf in h]
    if args.json:
        print(json.dumps({"rig": rig.name, "as_built": args.as_built,
                          "discrete": not args.continuous, "freqs_hz": freqs.tolist(),
                          "axes": list(AXES), "units": list(UNITS),
                          "h_re": h.real.tolist(), "h_im": h.imag.tolist(),
                          "abs": np.abs(h).tolist(), "cond": cond}))
        return 0
    for f, hf, c in zip(freqs, h, cond, strict=True):
        print(f"f = {f:g} Hz   cond = {c:.1f}   |H| (DOF per N on legs 1..6)")
        for i, ax in enumerate(AXES):
            row = "  ".join(f"{v:9.4g}" for v in np.abs(hf[i]))
            print(f"  {ax:>2}  {row}   {UNITS[i]}")
    return 0


def command(name: str, argv: list[str]) -> int:
    """Entry point of the dispatcher (microvib/cli.py)."""
    handlers = {"rig": _rig_cmd, "modes": _modes_cmd, "frf-model": _frf_cmd}
    if name not in handlers:
        print(f"microvib: plant_sim has no command {name!r}", file=sys.stderr)
        return 2
    try:
        return handlers[name](argv)
    except RigError as exc:
        print(f"microvib {name}: invalid rig\n{exc}", file=sys.stderr)
        return 1
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
