"""`microvib recordings` and `microvib export`: run files on the command line.

    microvib recordings [--dir DIR] [--json]
    microvib export RUN [--dir DIR] [--uff58 FILE [--ascii]] [--csv FILE]
                        [--sweep-uff58 FILE [--axis AXIS]] [--sweep-csv FILE]

RUN is a file path, a file name in DIR, or a (prefix of a) run uid. DIR defaults to
MICROVIB_DAQ_RECORDINGS_DIR or ./runs. Exit codes: 0 ok, 1 nothing to export (no FRF or
no results in that run), 2 usage error or unknown run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from microvib.daq.shell.export import ExportError, export_csv, export_uff58
from microvib.daq.shell.sweep_export import export_sweep_csv, export_sweep_uff58
from microvib.proto.runfile import RunFileError, find_run, list_runs


def _default_dir() -> str:
    return os.environ.get("MICROVIB_DAQ_RECORDINGS_DIR", "./runs")


def recordings(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="microvib recordings", description="List recorded runs")
    p.add_argument("--dir", default=_default_dir(), help="recordings directory")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = p.parse_args(argv)
    runs = list_runs(args.dir)
    if args.json:
        print(json.dumps({"dir": args.dir, "runs": [r.as_dict() for r in runs]}, indent=1))
        return 0
    if not runs:
        print(f"no recordings in {args.dir}")
        return 0
    print(f"{'start':<29} {'status':<11} {'test':<24} {'ticks':>9} {'gaps':>4}  path")
    for r in runs:
        print(f"{r.start:<29} {r.status:<11} {r.test[:24]:<24} {r.ticks:>9} {r.gaps:>4}  "
              f"{r.path}")
    return 0


def export(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="microvib export",
                                description="Export a run's FRF (UFF58) or line results (CSV)")
    p.add_argument("run", help="run file, file name in --dir, or run uid (prefix)")
    p.add_argument("--dir", default=_default_dir(), help="recordings directory")
    p.add_argument("--uff58", metavar="FILE", help="write the identified FRF as UFF58")
    p.add_argument("--ascii", action="store_true", help="ASCII UFF instead of binary")
    p.add_argument("--csv", metavar="FILE", help="write the line results as CSV")
    p.add_argument("--sweep-uff58", metavar="FILE", help="a sweep: write the transfer from "
                   "the platform's axis to every channel as UFF58")
    p.add_argument("--axis", help="with --sweep-uff58: the platform axis (default: the "
                   "sweep's first)")
    p.add_argument("--sweep-csv", metavar="FILE", help="a sweep: write its measured profile "
                   "(swept axes and limit channels per point) as CSV")
    args = p.parse_args(argv)
    if not (args.uff58 or args.csv or args.sweep_uff58 or args.sweep_csv):
        p.error("nothing to do: give --uff58, --csv, --sweep-uff58 or --sweep-csv FILE")
    try:
        path = find_run(args.run, args.dir)
    except RunFileError as exc:
        print(f"microvib export: {exc}", file=sys.stderr)
        return 2
    status = 0
    for flag, fn in (("uff58", lambda out: export_uff58(path, out, binary=not args.ascii)),
                     ("csv", lambda out: export_csv(path, out)),
                     ("sweep_csv", lambda out: export_sweep_csv(path, out)),
                     ("sweep_uff58", lambda out: export_sweep_uff58(
                         path, out, args.axis, binary=not args.ascii))):
        out = getattr(args, flag)
        if not out:
            continue
        try:
            n = fn(out)
        except (ExportError, RunFileError) as exc:
            print(f"microvib export: {exc}", file=sys.stderr)
            status = 1
            continue
        print(f"{out}: {n} {'rows' if flag.endswith('csv') else 'datasets'} from {path}")
    return status


def command(name: str, argv: list[str]) -> int:
    """Entry point of the `microvib` dispatcher for "recordings" and "export"."""
    try:
        if name == "recordings":
            return recordings(argv)
        if name == "export":
            return export(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    print(f"microvib.daq.cli: unknown command {name!r}", file=sys.stderr)
    return 2
