"""`microvib report RUN [RUN...] [-o FILE]`: one self-contained HTML report of recorded runs.

RUN is a recording file, a file name in the recordings directory, or (a unique prefix of) a
run uid. Several RUNs (for example the 18 rows of paper-table3) go into one file.
Exit codes: 0 written; 2 usage error or a RUN that cannot be found or read.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from microvib.master_ui.report import render_html
from microvib.master_ui.report_data import load_recording
from microvib.proto.runfile import RunFileError, find_run


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="microvib report", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", metavar="RUN", help="recording path, name or run uid")
    p.add_argument("-o", "--output", type=Path,
                   help="HTML file to write (default: <first run>.html in the current dir)")
    p.add_argument("--recordings-dir", default=os.environ.get(
        "MICROVIB_DAQ_RECORDINGS_DIR", "runs"), help="where run ids are looked up (./runs)")
    p.add_argument("--title", help="report title")
    return p.parse_args(argv)


def command(name: str, argv: list[str]) -> int:
    try:
        args = parse_args(argv)
    except SystemExit as exc:
        return 0 if exc.code == 0 else 2
    runs = []
    for ref in args.runs:
        try:
            path = find_run(ref, args.recordings_dir)
            runs.append(load_recording(path))
        except (RunFileError, OSError, KeyError, ValueError) as exc:
            print(f"microvib report: {exc}", file=sys.stderr)
            return 2
    title = args.title or ("microvib report: " + ", ".join(r.test for r in runs[:3])
                           + (f" and {len(runs) - 3} more" if len(runs) > 3 else ""))
    out = args.output or Path(f"{Path(runs[0].source.split()[-1]).stem or 'report'}.html")
    out.write_text(render_html(runs, title), encoding="utf-8")
    print(f"microvib report: wrote {out} ({out.stat().st_size / 1e3:.0f} kB, "
          f"{len(runs)} run(s))")
    return 0


if __name__ == "__main__":
    sys.exit(command("report", sys.argv[1:]))
