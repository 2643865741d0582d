"""`microvib run SPEC`: a headless test on a private lab, results as table, JSON, CSV, HTML.

The lab (router, plant, DAQ, controller) runs on a free loopback port under a rig key of
its own, so it never meets another lab; with `--connect ENDPOINT --rig-key KEY` the test
runs on a lab that is already running instead (`microvib lab --plant external` and a
driver), as the operator's role `cli`. Each row of a multi-row preset (paper-table3,
paper-table4) runs as its own test: load, identify, start, wait for the end.

Exit codes (the run's verdict, the same as the "status" of the JSON, the table, the
recording and the report):
  0  every line passed, or is "uncertain" (inside its alarm band within its uncertainty:
     listed on stderr)
  1  a line is out of its alarm or abort band ("alarm", "abort")
  2  usage or spec error
  3  refused (e.g. a spec beyond the actuators, before anything moved), aborted,
     faulted, interrupted or could not complete (the lab did not start, a timeout)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from microvib import tls
from microvib.master_ui.core import results as res
from microvib.master_ui.core.sweep_results import sweep_json, sweep_statuses, sweep_table
from microvib.master_ui.shell.client import CommandError, ControllerClient, Follower
from microvib.master_ui.shell.lab import ChildDied, Lab, LabOptions, realtime_precheck
from microvib.master_ui.shell.net import free_port, unique_rig_key
from microvib.master_ui.shell.plant import fetch_plant_info
from microvib.master_ui.shell.progress_bar import Progress
from microvib.master_ui.shell.runner import FaultLatched, Outcome, RunStuck, TestRunner
from microvib.proto import messages as m
from microvib.proto.arguments import add_rig_file, add_rig_key
from microvib.proto.codec import Codec
from microvib.proto.credentials import CredentialsError
from microvib.proto.credentials import load as load_credentials
from microvib.proto.messages import to_builtins
from microvib.proto.settings import link_settings
from microvib.proto.states import Seq
from microvib.proto.sweepspec import AnySpec, SweepSpec, load_any
from microvib.proto.testspec import SpecError
from microvib.proto.transport import Link

EXIT_PASS, EXIT_OUT_OF_BAND, EXIT_USAGE, EXIT_ABORTED = 0, 1, 2, 3  # see res.exit_code


class _Usage(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _Usage(f"{self.prog}: {message}")


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = _Parser(prog="microvib run", description=__doc__.split("\n\n")[0],
                epilog=__doc__.split("\n\n", 2)[2],
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="test spec TOML file or preset name (e.g. paper-table5)")
    add_rig_file(p)
    p.add_argument("--pace", choices=["fast", "realtime"], default="fast")
    p.add_argument("--iterate", type=int, metavar="N", help="eq. (15) iterations (0-20)")
    p.add_argument("--identify", choices=["stepped", "multisine"],
                   help="identification method (default: the spec's)")
    p.add_argument("--frf", dest="frf_file", type=Path, help="drive from this FRF instead "
                   "of identifying: JSON with freqs_hz, h_re, h_im (n x 6 x 6), e.g. the "
                   "output of `microvib frf-model --json`")
    p.add_argument("--json", dest="json_file", type=Path, help="write results JSON here")
    p.add_argument("--csv", dest="csv_file", type=Path, help="write results CSV here")
    p.add_argument("--html", dest="html_file", type=Path, help="write the HTML report here")
    p.add_argument("--stall-timeout", type=float, default=30.0, metavar="S",
                   help="give up when the controller makes no progress for S s (wall)")
    p.add_argument("--log-dir", type=Path, help="service logs (default: a temporary "
                   "directory, kept only when the run fails)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--reset-faults", action="store_true",
                   help="Reset a controller latched in FAULT (a plant or DAQ lost before) "
                        "instead of stopping with exit 3")
    p.add_argument("--units", choices=list(res.UNIT_SYSTEMS), default="operator",
                   help="units of the table, JSON and CSV: operator (mg, mrad/s^2), si "
                   "(m/s^2, rad/s^2) or g (g, rad/s^2); recordings are always SI")
    p.add_argument("--connect", metavar="ENDPOINT", help="run on a lab that is already "
                   "running (e.g. `microvib lab --plant external`), its plant whatever it "
                   "is, instead of a private one (its controller's pace applies, --pace "
                   "does not); needs --rig-key")
    add_rig_key(p, extra="with --connect: the lab's rig key")
    p.add_argument("--credentials", metavar="FILE", help="with --connect: the lab's "
                   "credentials file (default: $MICROVIB_LAB_CREDENTIALS, else the "
                   "development file)")
    p.add_argument("--direct", action="store_true",
                   help="the private lab's controller, plant and DAQ link to each other "
                        "directly over mutual TLS (certificates made for this run), each "
                        "guarding its links with the router's access rules: the block path "
                        "skips the router's hop")
    args = p.parse_args(argv)
    if args.connect and args.direct:
        raise _Usage("microvib run: --direct sets up a private lab's links; with --connect "
                     "the lab's own links are used")
    if args.connect and not args.rig_key:
        raise _Usage("microvib run: --connect needs --rig-key (the lab prints it)")
    if args.connect and args.rig_file:
        raise _Usage("microvib run: --rig describes a private lab's plant; with --connect "
                     "the lab's own plant is used")
    if args.iterate is not None and not 0 <= args.iterate <= 20:
        raise _Usage("microvib run: --iterate: 0 to 20")
    rig = Path(args.rig_file) if args.rig_file else None
    if rig is not None and not rig.is_file() and (rig.suffix or len(rig.parts) > 1):
        # a bare name is a bundled rig's, which the plant resolves (and refuses if unknown)
        raise _Usage(f"microvib run: --rig {args.rig_file}: no such file")
    if args.frf_file is not None:
        if args.identify:
            raise _Usage("microvib run: --frf and --identify exclude each other")
        args.frf = load_frf_json(args.frf_file)
    else:
        args.frf = None
    return args


def load_frf_json(path: Path) -> m.FrfMsg:
    """An FrfMsg from JSON {"freqs_hz": [n], "h_re": [n][6][6], "h_im": [n][6][6],
    "method"?: str} (the shape of `microvib frf-model --json`); _Usage if it does not fit."""
    import numpy as np

    try:
        data = json.loads(path.read_text())
        f = np.asarray(data["freqs_hz"], dtype=float)
        h_re = np.asarray(data["h_re"], dtype="<f8")
        h_im = np.asarray(data["h_im"], dtype="<f8")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _Usage(f"microvib run: --frf {path}: {type(exc).__name__}: {exc}") from None
    if f.ndim != 1 or h_re.shape != (len(f), 6, 6) or h_im.shape != h_re.shape:
        raise _Usage(f"microvib run: --frf {path}: need freqs_hz (n) and h_re, h_im "
                     f"(n x 6 x 6); got {f.shape}, {h_re.shape}, {h_im.shape}")
    h = h_re + 1j * h_im
    return m.FrfMsg.of(run_uid="", method=str(data.get("method", "model")), freqs_hz=f,
                       h=h, cond=np.linalg.cond(h))


def command(name: str, argv: list[str]) -> int:
    try:
        args = parse_args(argv)
        specs = load_any(args.spec)
    except _Usage as exc:
        print(exc, file=sys.stderr)
        return EXIT_USAGE
    except SpecError as exc:
        print(f"microvib run: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.connect:
        try:
            return _run_connected(args, specs)
        except KeyboardInterrupt:
            print("\nmicrovib run: interrupted", file=sys.stderr)
        except (OSError, TimeoutError, CommandError, FaultLatched, CredentialsError,
                zenoh.ZError) as exc:
            print(f"\nmicrovib run: {args.connect} ({args.rig_key}): {exc}", file=sys.stderr)
        return EXIT_ABORTED
    if args.pace == "realtime":
        realtime_precheck("microvib run")
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="microvib-run-"))
    certs = Path(tempfile.mkdtemp(prefix="microvib-run-tls-")) if args.direct else None
    try:
        tls_dir = str(tls.make(certs / "certs")) if certs else None
        opts = LabOptions(port=free_port(), rig_key=unique_rig_key("run"), pace=args.pace,
                          rig_file=args.rig_file, log_dir=log_dir,
                          services=("plant", "daq", "controller"), tls_dir=tls_dir,
                          direct=args.direct)
        code = _run_lab(args, specs, opts)
    except tls.TlsError as exc:
        print(f"microvib run: --direct: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("\nmicrovib run: interrupted", file=sys.stderr)
        return EXIT_ABORTED
    except CredentialsError as exc:  # before anything started: nothing to look at
        print(f"microvib run: {exc}", file=sys.stderr)
        if args.log_dir is None:
            shutil.rmtree(log_dir, ignore_errors=True)
        return EXIT_ABORTED
    except (OSError, TimeoutError, ChildDied, CommandError, FaultLatched) as exc:
        print(f"\nmicrovib run: {exc}\nmicrovib run: service logs in {log_dir}",
              file=sys.stderr)
        return EXIT_ABORTED
    finally:
        if certs is not None:
            shutil.rmtree(certs, ignore_errors=True)
    if code != EXIT_ABORTED and args.log_dir is None:
        shutil.rmtree(log_dir, ignore_errors=True)
    elif code == EXIT_ABORTED:
        print(f"microvib run: service logs in {log_dir}", file=sys.stderr)
    return code


def _run_lab(args: argparse.Namespace, specs: list[AnySpec], opts: LabOptions) -> int:
    with Lab(opts) as lab:
        assert lab.link is not None
        return _run_on(lab.link, args, specs, lambda: _check_children(lab))


def _run_connected(args: argparse.Namespace, specs: list[AnySpec]) -> int:
    """On a running lab (--connect, --rig-key), its plant whatever it is: as role cli."""
    creds = load_credentials(args.credentials)[1]
    with Link(link_settings("cli", args.rig_key, [args.connect], creds), "cli") as link:
        # A FAULT latched by an earlier run (e.g. "plant lost"): Reset with --reset-faults
        # (TestRunner.wait_ready), else stop saying so.
        return _run_on(link, args, specs, None, ready_s=args.stall_timeout)


def _run_on(link: Link, args: argparse.Namespace, specs: list[AnySpec],
            health: Callable[[], None] | None, ready_s: float = 30.0) -> int:
    progress = Progress(len(specs), args.quiet)
    follower = Follower(link)
    recording = _RecordingWatch(link)
    client = ControllerClient(link.session, link.keys)
    runner = TestRunner(client, follower, identify=args.identify,
                        iterations=args.iterate, frf=args.frf, stall_s=args.stall_timeout,
                        on_progress=progress, recording_of=recording.path_of,
                        health=health, reset_faults=args.reset_faults,
                        say=lambda text: print(f"microvib run: {text}", file=sys.stderr))
    try:
        runner.wait_ready(ready_s)
    except FaultLatched as exc:
        print(f"microvib run: {exc}", file=sys.stderr)
        return EXIT_ABORTED
    if _refused(runner, specs):  # every row's limits, before anything moves
        return EXIT_ABORTED
    outcomes: list[Outcome] = []
    t0 = time.perf_counter()
    try:
        for i, spec in enumerate(specs, 1):
            progress.begin(i, spec, follower.status.k if follower.status else 0)
            outcomes.append(runner.run(spec))
            _warn_fill(outcomes[-1])
            if outcomes[-1].state == Seq.FAULT:
                break  # latched: the lab needs attention; an abort ends only its row
    except (RunStuck, ChildDied) as exc:
        progress.end()
        print(f"microvib run: {exc}", file=sys.stderr)
        return EXIT_ABORTED
    except KeyboardInterrupt:
        progress.end()
        with contextlib.suppress(Exception):  # ramp down before the lab goes away
            client.send(m.Abort(reason="microvib run "
                                "interrupted"), timeout_s=2.0)
        print("microvib run: interrupted", file=sys.stderr)
        return EXIT_ABORTED
    wall_s = time.perf_counter() - t0
    progress.end()
    plant_info = recording.plant_info()
    follower.close()
    recording.close()
    return _report(args, specs, outcomes, wall_s, plant_info)


def _report(args: argparse.Namespace, specs: list[AnySpec], outcomes: list[Outcome],
            wall_s: float, plant_info: m.PlantInfo | None) -> int:
    # a sweep's profile points are not table rows: its figures go under "sweep"
    rows = res.in_units([r for o in outcomes if o.results and not isinstance(o.spec, SweepSpec)
                         for r in res.rows_from_results(o.results)], args.units)
    sweep = sweep_json([(o.spec.name, dict(e.data)) for o in outcomes
                        if isinstance(o.spec, SweepSpec)
                        for e in o.events if e.kind == "sweep_pass" and e.source == "controller"])
    summary = res.RunSummary(
        test=args.spec if len(specs) > 1 else specs[0].name,
        iterations=args.iterate if args.iterate is not None else max(
            (s.iteration.count for s in specs if not isinstance(s, SweepSpec)), default=0),
        ident_method=outcomes[0].ident_method if outcomes else "",
        ident_emulated_s=sum(o.ident_emulated_s for o in outcomes),
        emulated_s=sum(o.emulated_s for o in outcomes), wall_s=wall_s)
    if rows or not sweep:
        print(res.table_text(rows))
    if sweep:
        print(sweep_table(sweep))
    for o in outcomes:
        print(f"run {o.run_uid or '-'}: {o.spec.name}"
              + (f" -> {o.recording}" if o.recording else ""))
    print(f"emulated {summary.emulated_s:.2f} s in {wall_s:.2f} s wall "
          f"(x{summary.emulated_s / max(wall_s, 1e-9):.0f}); identification "
          f"{summary.ident_method} {summary.ident_emulated_s:.2f} s emulated")
    ended = [(o.state or "incomplete").lower() for o in outcomes if not o.completed]
    if len(outcomes) < len(specs):
        ended.append("not run")
    status = res.run_status([o.results for o in outcomes if o.results], ended)
    if not ended and sweep:  # a sweep's final results are its last pass's: every pass's
        status = res.worst([status, *sweep_statuses(sweep)])
    if args.json_file:
        doc = {**res.run_json(summary, rows, status), "frf_fill": _frf_fill_json(outcomes),
               "units": args.units, **({"sweep": sweep} if sweep else {}),
               "runs": [{"test": o.spec.name, "run_uid": o.run_uid,
                         "recording": o.recording, "pace": o.pace,
                         "task": to_builtins(o.task) if o.task else None}
                        for o in outcomes]}
        args.json_file.write_text(json.dumps(doc, indent=2) + "\n")
    if args.csv_file:
        args.csv_file.write_text(res.csv_text(rows))
    if args.html_file:
        from microvib.master_ui.shell.reports import report_for_outcomes

        args.html_file.write_text(report_for_outcomes(outcomes, plant_info, summary))
    failed = [o for o in outcomes if not o.completed]
    for o in failed:
        print(f"microvib run: {o.spec.name} ended {o.state or 'incomplete'}"
              f"{': ' + o.reason if o.reason else ''}", file=sys.stderr)
    if len(outcomes) < len(specs):
        print(f"microvib run: {len(specs) - len(outcomes)} row(s) not run after the fault",
              file=sys.stderr)
    for r in rows:
        if r.status == "uncertain":
            print(f"microvib run: {r.test} {r.axis} {r.freq_hz:g} Hz: uncertain (error "
                  f"{r.error_pct:+.2f} %, u {r.uncertainty:.3g} {r.unit}): the alarm band "
                  "lies within the measurement's uncertainty", file=sys.stderr)
    return res.exit_code(status)


def _refused(runner: TestRunner, specs: list[AnySpec]) -> bool:
    """CheckTest every row (the controller predicts the drive and the identification
    from the rig's model); print every violation of the refused ones."""
    refused = [o for o in (runner.check(s) for s in specs) if o is not None]
    _print_refusals(refused)
    return bool(refused)


def _print_refusals(refused: list[Outcome]) -> None:
    """Every violation of every refused row, one line each, on stderr."""
    for o in refused:
        print(f"microvib run: {o.spec.name} refused before identification (nothing moved)",
              file=sys.stderr)
        for v in o.violations:
            print(f"microvib run:   {v.get('message', v)}", file=sys.stderr)
        if not o.violations:
            print(f"microvib run:   {o.reason}", file=sys.stderr)


def _warn_fill(o: Outcome) -> None:
    """A warning per test line whose H was not measured at its own frequency."""
    for i, note in enumerate(o.frf_fill):
        if note.get("method") != "measured":
            print(f"microvib run: warning: {o.spec.name} line {i} ({note.get('freq_hz'):g} "
                  f"Hz): FRF {note.get('note')}", file=sys.stderr)


def _frf_fill_json(outcomes: list[Outcome]) -> list[dict[str, object]]:
    """The results JSON's "frf_fill": per test line of every row, how H was obtained."""
    return [{"test": o.spec.name, "line": i, **note} for o in outcomes
            for i, note in enumerate(o.frf_fill)]


def _check_children(lab: Lab) -> None:
    """Raise ChildDied as soon as a lab process has exited."""
    for name, proc in lab.children.items():
        if proc.poll() is not None:
            raise ChildDied(name, proc.returncode, lab.log_path(name))


class _RecordingWatch:
    """Follows the DAQ's events for the recording of each run (run uid -> file path)."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self._paths: dict[str, str] = {}
        self._cond = threading.Condition()
        self._sub = link.subscribe(link.keys.events("daq"), Codec(m.Event), self._on)

    def _on(self, ev: m.Event) -> None:
        path = ev.data.get("path")
        if ev.kind == "recording_opened" and isinstance(path, str):
            with self._cond:
                self._paths[str(ev.data.get("run_uid", ""))] = path
                self._cond.notify_all()

    def path_of(self, run_uid: str, timeout_s: float = 1.0) -> str:
        """The recording of run_uid ('' when the DAQ announced none within timeout_s)."""
        with self._cond:
            self._cond.wait_for(lambda: run_uid in self._paths, timeout_s)
            return self._paths.get(run_uid, "")

    def plant_info(self) -> m.PlantInfo | None:
        return fetch_plant_info(self.link, timeout_s=2.0)

    def close(self) -> None:
        self._sub.undeclare()


if __name__ == "__main__":
    sys.exit(command("run", sys.argv[1:]))
