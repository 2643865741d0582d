"""`microvib verify`: seeded random tests on the paper rig and a light payload, checked
against the truth.

Each case is a random line set (microvib.verification.random_spec) run on a private lab
(router, plant, DAQ, controller on loopback) as `microvib run` runs it: identify, drive,
dwell; then again from the same FRF with `--iterate 3`. Cases are grouped by rig seed, so
each group is a new instrument realisation (sensor misalignment and sensitivity, leg
spread): the stated uncertainty is then checked against errors that vary as real ones do.

Every figure is checked against the recording: an independent estimate from the raw
channels and the true motion the simulated plant recorded (see verification.py), and the
verdict is compared across the results message, the table, the JSON, the HDF5 file, the
HTML report and the exit code. Prints the figures; --json writes them all.

Exit code 0 when every acceptance point holds, 1 when one does not, 2 usage.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
import threading
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from microvib import verification as ver
from microvib import verify_selfcal as vsc
from microvib.master_ui.core import results as res
from microvib.master_ui.shell.client import ControllerClient, Follower
from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.master_ui.shell.net import free_port, unique_rig_key
from microvib.master_ui.shell.reports import report_for_outcomes
from microvib.master_ui.shell.runner import Outcome, TestRunner
from microvib.plant_sim.core import toml_out
from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.core.modes import modes
from microvib.plant_sim.core.rig import Rig, _home_jacobian
from microvib.plant_sim.rig_file import BUNDLED_DIR, load_rig
from microvib.polling import wait_for
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.testspec import TestSpec, parse_spec
from microvib.proto.transport import Link

RIGS = ("paper", "light-payload")


def rig_model(rig: Rig) -> ver.RigModel:
    """The case generator's view of a rig (its model FRF, limits, in-band modes)."""
    ms = modes(rig)
    lo, hi = rig.band_hz
    in_band = tuple(md.freq_hz for md in ms if lo <= md.freq_hz <= hi)
    # the slowest ring-down sets the settle time; leg dampers give the paper rig >= 3.5 %
    zeta = float(rig.modal_damping.zetas().min()) if rig.modal_damping else 0.035
    f1 = min(md.freq_hz for md in ms)
    a = rig.actuator
    return ver.RigModel(rig.name, (lo, hi), in_band, lambda f: frf_model(rig, f),
                        _home_jacobian(rig), a.peak_force_n, a.continuous_force_n,
                        a.stroke_m, a.max_speed_m_s, 1.0 / (zeta * 2 * np.pi * f1))


@dataclass(frozen=True)
class SensorTolerances:
    """The sensor set's calibration tolerances of the verify rigs (1-sigma): misalignment_rad
    per tilt angle, sensitivity_rel relative; None keeps the bundled rig's (5 mrad, 0.5 %).
    The plant draws its misalignment and sensitivity spread from them and states them in
    its channel table, as a calibration certificate would."""

    misalignment_rad: float | None = None
    sensitivity_rel: float | None = None

    def tag(self) -> str:
        """A file-name part naming the override ('' when none)."""
        parts = [f"a{self.misalignment_rad:g}" if self.misalignment_rad is not None else "",
                 f"s{self.sensitivity_rel:g}" if self.sensitivity_rel is not None else ""]
        return "".join(f"-{x}" for x in parts if x)


def _rig_file(name: str, seed: int, folder: Path,
              tolerances: SensorTolerances = SensorTolerances()) -> Path:
    """The bundled rig `name` with another seed (a new instrument realisation) and, if
    given, other sensor tolerances."""
    data = tomllib.loads((BUNDLED_DIR / f"{name}.toml").read_text())
    data["seed"] = seed
    if tolerances.misalignment_rad is not None:
        data["sensors"]["misalignment_rad"] = tolerances.misalignment_rad
    if tolerances.sensitivity_rel is not None:
        data["spread"]["sensitivity_rel"] = tolerances.sensitivity_rel
    path = folder / f"{name}-{seed}{tolerances.tag()}.toml"
    path.write_text(toml_out.dumps(data))
    load_rig(path)  # fail here, not in the plant, if the file does not load
    return path


def read_recording(path: str, closed_event: Callable[[str, float], bool] | None = None
                   ) -> tuple[dict[str, np.ndarray], list[m.LineResult]]:
    """The arrays the independent check needs, and the final result rows, read from the
    HDF5 file with h5py alone, once the DAQ has closed it (bounded: 120 s).

    closed_event(path, timeout_s): True once the DAQ announced the file closed. Given, the
    file is opened only after that: an open while the DAQ closes it takes a lock its
    close then cannot (it failed 'unable to lock file' and marked the run failed). Without
    it (or when the announcement never comes), the file is polled until it says so."""
    def closed() -> bool:
        try:
            with h5py.File(path, "r", swmr=True) as f:
                return "status" in f.attrs
        except OSError:  # still locked by the writer before it switched to SWMR
            return False

    if closed_event is None or not closed_event(path, 120.0):
        wait_for(closed, 120.0, f"the DAQ to close {path}", poll_s=0.1)
    with h5py.File(path, "r", swmr=True) as f:
        if "verification/accel6_true" not in f:
            raise ValueError(f"{path}: no verification/accel6_true (not a simulated plant?)")
        ch = f["channels"]
        rec = {"volts": f["sensors/volts"][:], "k": f["sensors/k"][:],
               "truth": f["verification/accel6_true"][:], "k_true": f["verification/k"][:],
               "position_m": ch["position_m"][:], "direction": ch["direction"][:],
               "sensitivity": ch["sensitivity_v_per_m_s2"][:],
               "noise_density": ch["noise_density_m_s2_rthz"][:]}
        rows = f["results"][:]
    final = rows[rows["final"]]
    lines = [m.LineResult(axis=r["axis"].decode(), freq_hz=float(r["freq_hz"]),
                          target=float(r["target"]), actual=float(r["actual"]),
                          phase_rad=float(r["phase_rad"]), error_pct=float(r["error_pct"]),
                          offaxis_pct=float(r["offaxis_pct"]), status=r["status"].decode(),
                          uncertainty=float(r["uncertainty"]), window_s=float(r["window_s"]),
                          window_k0=int(r["window_k0"]),
                          window_taper=r["window_taper"].decode()) for r in final]
    return rec, lines


def verdicts_agree(o: Outcome, file_lines: list[m.LineResult], info: m.PlantInfo | None
                   ) -> list[str]:
    """Where the results message, the table, the JSON, the HDF5 file, the report and the
    exit code disagree on the verdict (empty when they agree)."""
    assert o.results is not None
    bad: list[str] = []
    wire = {(ln.freq_hz, ln.axis): ln.status for ln in o.results.lines}
    disk = {(ln.freq_hz, ln.axis): ln.status for ln in file_lines}
    if wire != disk:
        bad.append(f"HDF5 statuses {disk} != published {wire}")
    rows = res.rows_from_results(o.results)
    status = res.run_status([o.results], [])
    summary = res.RunSummary(o.spec.name, 0, o.ident_method, o.ident_emulated_s,
                             o.emulated_s, 0.0)
    doc = res.run_json(summary, rows, status)
    if doc["status"] != status or [ln["status"] for ln in doc["lines"]] != [  # type: ignore[attr-defined]
            r.status for r in rows]:
        bad.append("JSON statuses differ from the table's")
    table = res.table_text(rows)
    shown = re.findall(r"\b(PASS|UNCERTAIN|ALARM|ABORT)\s*$", table, re.M)
    if shown != [r.status.upper() for r in rows]:
        bad.append(f"table shows {shown}")
    html = report_for_outcomes([o], info, summary)
    in_report = re.findall(r">(PASS|UNCERTAIN|ALARM|ABORT)</td></tr>", html)
    want = [r.status.upper() for r in rows]
    if not in_report or in_report != want * (len(in_report) // max(1, len(want))):
        bad.append(f"report shows {in_report}")
    worst = res.worst(r.status for r in rows)
    if worst != status:
        bad.append(f"rows' worst {worst} != run status {status}")
    expect = 1 if any(r.status in ("alarm", "abort") for r in rows) else 0
    if res.exit_code(status) != expect:
        bad.append(f"exit code {res.exit_code(status)} for status {status}")
    return bad


@dataclass
class CaseResult:
    """One case: the spec, the run without and with iteration, their checks."""

    name: str
    rig: str
    spec: dict[str, object]
    plain: ver.RunCheck | None = None
    iterated: ver.RunCheck | None = None
    failures: list[str] = field(default_factory=list)
    selfcal: list[ver.LineCheck] = field(default_factory=list)  # plain, sensors corrected
    selfcal_note: str = ""


def _check_outcome(o: Outcome, info: m.PlantInfo | None, alarm_pct: float, what: str,
                   closed_event: Callable[[str, float], bool] | None = None
                   ) -> tuple[ver.RunCheck | None, list[str]]:
    if not o.completed:
        return None, [f"{what}: ended {o.state} ({o.reason})"]
    try:
        rec, lines = read_recording(o.recording, closed_event)
    except (OSError, ValueError, TimeoutError, KeyError) as exc:
        return None, [f"{what}: recording {o.recording!r} unreadable: {exc}"]
    chk = ver.check_run(o.spec.name, lines, rec, alarm_pct)
    return chk, [f"{what}: {x}" for x in chk.failures + verdicts_agree(o, lines, info)]


def run_group(rig_name: str, seed: int, specs: list[dict[str, object]], folder: Path,
              iterate: int, keep: bool = False,
              tolerances: SensorTolerances = SensorTolerances(),
              selfcal: bool = False) -> list[CaseResult]:
    """Run `specs` on one lab of rig `rig_name` with rig seed `seed`; with `selfcal`, each
    plain run's lines also estimated with the sensor set calibrated in situ from the case's
    identification (verify_selfcal)."""
    rig_path = _rig_file(rig_name, seed, folder, tolerances)
    opts = LabOptions(port=free_port(), rig_key=unique_rig_key("verify"), pace="fast",
                      rig_file=str(rig_path), log_dir=folder / f"logs-{rig_name}-{seed}",
                      recordings_dir=str(folder / f"rec-{rig_name}-{seed}"),
                      services=("plant", "daq", "controller"))
    out: list[CaseResult] = []
    with Lab(opts) as lab:
        assert lab.link is not None
        follower = Follower(lab.link)
        recordings = _Recordings(lab.link)
        client = ControllerClient(lab.link.session, lab.link.keys)
        runner = TestRunner(client, follower, iterations=0, recording_of=recordings.path_of,
                            reset_faults=True)  # a case's FAULT is its failure, not the next's
        runner.wait_ready()
        info = recordings.plant_info()
        def checked(run_with: TestRunner, spec: TestSpec, case: CaseResult, what: str
                    ) -> tuple[Outcome | None, ver.RunCheck | None]:
            """One run of a case and its check; its failures go to case.failures."""
            o = _run_case(run_with, spec, case, what)
            if o is None:
                return None, None
            check, fails = _check_outcome(o, info, spec.alarm_pct, what, recordings.closed)
            case.failures += fails
            return o, check

        for raw in specs:
            spec = parse_spec(raw)
            case = CaseResult(spec.name, rig_name, raw)
            o0, case.plain = checked(runner, spec, case, "plain")
            if o0 is None:
                out.append(case)
                continue
            if selfcal and case.plain is not None:
                _selfcal_case(case, o0.recording,
                              case_recordings(Path(opts.recordings_dir or "."), spec.name),
                              recordings.closed)
            if iterate and o0.completed and o0.frf is not None:
                it_runner = TestRunner(client, follower, iterations=iterate, frf=o0.frf,
                                       recording_of=recordings.path_of, reset_faults=True)
                o3, case.iterated = checked(it_runner, spec, case, "iterated")
                if o3 is None:
                    out.append(case)
                    continue
                case.failures += _iteration_failures(case)
            out.append(case)
            if not keep and not case.failures:  # a few hundred MB a run: keep the failed
                for path in case_recordings(Path(opts.recordings_dir or "."), spec.name):
                    path.unlink()
        follower.close()
        recordings.close()
    return out


def _run_case(runner: TestRunner, spec: TestSpec, case: CaseResult, what: str
              ) -> Outcome | None:
    """runner.run(spec), or None with the reason among case.failures when the run could
    not be made at all (the controller not ready, a lab process gone): one case's trouble
    is that case's failure, and the suite goes on to the next."""
    try:
        return runner.run(spec)
    except (RuntimeError, TimeoutError) as exc:
        case.failures.append(f"{what}: not run: {type(exc).__name__}: {exc}")
        return None


def _selfcal_case(case: CaseResult, recording: str, paths: list[Path],
                  closed_event: Callable[[str, float], bool]) -> None:
    """case.selfcal: the plain run's lines with the sensors calibrated from the case's
    identification recording (none when the case has none: a run from a loaded FRF)."""
    ident = vsc.identification_of(paths)
    if ident is None:
        case.selfcal_note = "no identification recording"
        return
    cal, chans = vsc.calibrate(ident)
    rec, lines = read_recording(recording, closed_event)
    case.selfcal = vsc.recheck(lines, rec, cal, chans)
    case.selfcal_note = (f"calibrated from {ident.name}: {cal.determined} of "
                         f"{len(cal.params)} parameters determined, residual RMS "
                         f"{cal.residual_rms_before:.3g} -> {cal.residual_rms_after:.3g} m/s^2")


def case_recordings(folder: Path, name: str) -> list[Path]:
    """The recordings of case `name` in `folder` (the DAQ names a run's file
    `<start>_<test name>_<run uid>.h5`), oldest first."""
    return sorted(folder.glob(f"*_{name}_*.h5"))


def _iteration_failures(case: CaseResult) -> list[str]:
    """Iteration may not make the true motion worse by more than one stated u."""
    if case.plain is None or case.iterated is None:
        return []
    bad = []
    for a, b in zip(case.plain.lines, case.iterated.lines, strict=True):
        if a.target <= 0:  # off-axis residuals are held to their own bound (check_run)
            continue
        worse = abs(b.truth - b.target) - abs(a.truth - a.target)
        if worse > max(a.u, b.u):
            bad.append(f"iterated: {b.freq_hz:g} Hz {b.axis}: true error grew by "
                       f"{worse:.3g} SI > u {max(a.u, b.u):.3g}")
    return bad


class _Recordings:
    """The DAQ's recording events (run uid -> file; the files it closed or gave up) and
    the plant's description."""

    def __init__(self, link: Link) -> None:
        from microvib.master_ui.shell.run_cli import _RecordingWatch

        self._watch = _RecordingWatch(link)
        self._ended: set[str] = set()
        self._cond = threading.Condition()
        self._sub = link.subscribe(link.keys.events("daq"), Codec(m.Event), self._on)

    def _on(self, ev: m.Event) -> None:
        path = ev.data.get("path")
        if ev.kind in ("recording_closed", "recording_failed") and isinstance(path, str):
            with self._cond:
                self._ended.add(path)
                self._cond.notify_all()

    def closed(self, path: str, timeout_s: float) -> bool:
        """True once the DAQ said it closed (or gave up) `path`, within timeout_s."""
        with self._cond:
            return self._cond.wait_for(lambda: path in self._ended, timeout_s)

    def path_of(self, run_uid: str) -> str:
        return self._watch.path_of(run_uid, timeout_s=5.0)

    def plant_info(self) -> m.PlantInfo | None:
        return self._watch.plant_info()

    def close(self) -> None:
        self._sub.undeclare()
        self._watch.close()


# --- figures -----------------------------------------------------------------------------


def summarise(cases: list[CaseResult]) -> dict[str, object]:
    """The acceptance figures over all cases."""
    plain = [c for k in cases if k.plain for c in k.plain.lines]
    iterated = [c for k in cases if k.iterated for c in k.iterated.lines]
    targets = [c for c in plain if c.target > 0]
    strong = [c for c in targets if c.target >= 20 * c.u]
    off = [c for c in plain if c.target == 0]
    z = np.array([c.z for c in plain])
    it_t = [c for c in iterated if c.target > 0]
    fine = [c for c in it_t if 2 * c.u <= 0.005 * c.target]
    return {**_strong_figures(targets, off),
        "cases": len(cases), "runs_failed": sum(bool(k.failures) for k in cases),
        "lines": len(targets), "axes_checked": len(plain),
        "max_true_error_pct_strong": max((abs(c.true_error_pct) for c in strong), default=0),
        "max_true_offaxis_pct": max((c.true_error_pct for c in off), default=0),
        "false_alarms": sum(c.status in ("alarm", "abort") and abs(c.true_error_pct) <= 5
                            for c in plain),
        "uncertain_lines": sum(c.status == "uncertain" for c in plain),
        "frac_beyond_2u": float(np.mean(z > 2)) if len(z) else 0.0,
        "frac_beyond_3u": float(np.mean(z > 3)) if len(z) else 0.0,
        "frac_beyond_2u_targets": float(np.mean([c.z > 2 for c in targets])) if targets
        else 0.0,
        "max_raw_vs_reported_rel": max((abs(c.reported - c.independent) / max(c.ref, 1e-30)
                                        for c in plain), default=0),
        "iterated_max_true_error_pct_where_noise_allows": max(
            (abs(c.true_error_pct) for c in fine), default=0),
        "iterated_frac_within_0p5_pct": float(np.mean([abs(c.true_error_pct) <= 0.5
                                                       for c in fine])) if fine else 0.0,
    }


def _reported_error_pct(c: ver.LineCheck) -> float:
    """The reported amplitude against the target, % (off-axis: % of the reference)."""
    return 100 * (c.reported - c.target) / (c.target if c.target > 0 else c.ref)


def _strong_figures(targets: list[ver.LineCheck], off: list[ver.LineCheck]
                    ) -> dict[str, object]:
    """The acceptance's 1 % point: target lines at least 20 u above their stated u, and
    off-axis axes whose reference is at least 20 u: the share within 1 % (reported and true)
    and the largest errors; and how large u is there (the calibration's share of it)."""
    strong = [c for c in targets if c.target >= 20 * c.u]
    off_s = [c for c in off if c.ref >= 20 * c.u]

    def share(xs: list[float]) -> float:
        return float(np.mean(np.abs(xs) <= 1.0)) if xs else 0.0

    rep = [_reported_error_pct(c) for c in strong]
    true = [c.true_error_pct for c in strong]
    rep_off = [_reported_error_pct(c) for c in off_s]
    true_off = [c.true_error_pct for c in off_s]
    u_pct = [100 * c.u / c.target for c in strong]
    # where an honest estimate allows the 1 % point (1 % >= 3 u), it should hold
    precise = [t for t, u in zip(true, u_pct, strict=True) if u <= 0.33]

    def within_1pct_or_3u(cs: list[ver.LineCheck]) -> float:
        """The share whose true motion is within 1 % of its reference or 3 u of the target."""
        return float(np.mean([abs(c.truth - c.target) <= max(0.01 * c.ref, 3 * c.u)
                              for c in cs])) if cs else 0.0
    return {
        "strong_lines": len(strong),
        "strong_frac_reported_le_1pct": share(rep),
        "strong_frac_true_le_1pct": share(true),
        "strong_max_reported_error_pct": max(np.abs(rep), default=0.0),
        "strong_frac_beyond_2u": float(np.mean([c.z > 2 for c in strong])) if strong else 0.0,
        "strong_max_u_pct": max(u_pct, default=0.0),
        "strong_frac_u_le_0p33_pct": float(np.mean(np.array(u_pct) <= 0.33)) if strong
        else 0.0,
        "strong_u_le_0p33_frac_true_le_1pct": share(precise),
        "strong_u_le_0p33_max_true_error_pct": max(np.abs(precise), default=0.0),
        "strong_frac_true_le_1pct_or_3u": within_1pct_or_3u(strong),
        "offaxis_strong": len(off_s),
        "offaxis_strong_frac_reported_le_1pct": share(rep_off),
        "offaxis_strong_frac_true_le_1pct": share(true_off),
        "offaxis_strong_max_reported_pct": max(np.abs(rep_off), default=0.0),
        "offaxis_strong_max_true_pct": max(np.abs(true_off), default=0.0),
        "offaxis_strong_frac_true_le_1pct_or_3u": within_1pct_or_3u(off_s),
    }


def _tolerance(top: float) -> Callable[[str], float]:
    def parse(text: str) -> float:
        v = float(text)
        if not 0.0 <= v <= top:
            raise argparse.ArgumentTypeError(f"{text}: expected 0 to {top:g}")
        return v
    return parse


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="microvib verify", description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=50, help="cases per rig (default 50)")
    p.add_argument("--per-seed", type=int, default=5, help="cases per rig seed (one lab)")
    p.add_argument("--rig", action="append", choices=RIGS, help="rig(s) (default: both)")
    p.add_argument("--seed", type=int, default=1, help="seed of the random cases")
    p.add_argument("--iterate", type=int, default=3, help="eq. (15) iterations of the second "
                   "run of each case (0: none)")
    p.add_argument("--identify", choices=["stepped", "multisine", "mixed"], default="mixed")
    p.add_argument("--json", dest="json_file", type=Path, help="write every figure here")
    p.add_argument("--keep", type=Path, help="keep the recordings and logs in this folder")
    p.add_argument("--only", action="append", metavar="NAME",
                   help="run only this case (e.g. vlight039; repeatable), on the rig "
                   "realisation it has in the full set")
    p.add_argument("--selfcal", action="store_true",
                   help="also estimate each plain run's lines with the sensor set calibrated "
                   "in situ from the case's identification, checked against the truth")
    p.add_argument("--misalignment-rad", type=_tolerance(0.1), metavar="RAD",
                   help="the sensors' alignment tolerance, 1-sigma per tilt angle, rad "
                   "(0 to 0.1; default: the rig's, 0.005)")
    p.add_argument("--sensitivity-rel", type=_tolerance(0.5), metavar="REL",
                   help="the sensors' sensitivity tolerance, 1-sigma relative (0 to 0.5; "
                   "default: the rig's, 0.005)")
    return p.parse_args(argv)


def cases_for(rig_name: str, n: int, seed: int, identify: str) -> list[dict[str, object]]:
    model = rig_model(load_rig(rig_name))
    rng = np.random.default_rng([seed, RIGS.index(rig_name)])
    methods = ("stepped", "multisine") if identify == "mixed" else (identify,)
    return [ver.random_spec(rng, model, f"v{rig_name[:5]}{i:03d}", methods[i % len(methods)])
            for i in range(n)]


def _leave_work_folder(folder: Path, failed: list[str]) -> None:
    """The temporary work folder (rig files, logs, the recordings of failed cases):
    removed when every case passed; else kept, and said where (a failed case's recordings
    are a few hundred MB, in a folder nothing else names)."""
    if not failed:
        shutil.rmtree(folder, ignore_errors=True)
        return
    print(f"microvib verify: the recordings and logs of {len(failed)} failed case(s) "
          f"({', '.join(failed)}) are kept in {folder}", file=sys.stderr)


def command(name: str, argv: list[str]) -> int:
    args = parse_args(argv)
    folder = args.keep or Path(tempfile.mkdtemp(prefix="microvib-verify-"))
    folder.mkdir(parents=True, exist_ok=True)
    cases: list[CaseResult] = []
    tolerances = SensorTolerances(args.misalignment_rad, args.sensitivity_rel)
    for rig_name in args.rig or RIGS:
        specs = cases_for(rig_name, args.cases, args.seed, args.identify)
        for g in range(0, len(specs), args.per_seed):
            seed = 1000 * args.seed + g // args.per_seed
            group = [x for x in specs[g:g + args.per_seed]
                     if not args.only or x["name"] in args.only]
            if not group:
                continue
            got = run_group(rig_name, seed, group, folder, args.iterate,
                            keep=args.keep is not None, tolerances=tolerances,
                            selfcal=args.selfcal)
            for c in got:
                mark = "ok" if not c.failures else "FAIL"
                print(f"{rig_name:13s} seed {seed} {c.name}: {mark}"
                      + "".join(f"\n    {x}" for x in c.failures), flush=True)
            cases += got
    figures = summarise(cases)
    if args.selfcal:
        figures["selfcal"] = vsc.figures(
            [c for k in cases if k.selfcal and k.plain for c in k.plain.lines],
            [c for k in cases if k.selfcal for c in k.selfcal])
    print(json.dumps(figures, indent=2, default=float))
    if args.json_file:
        args.json_file.write_text(json.dumps({"figures": figures, "cases": [
            {"name": c.name, "rig": c.rig, "spec": c.spec, "failures": c.failures,
             "lines": [vars(x) for x in (c.plain.lines if c.plain else [])],
             "iterated_lines": [vars(x) for x in (c.iterated.lines if c.iterated else [])],
             "selfcal_lines": [vars(x) for x in c.selfcal], "selfcal_note": c.selfcal_note}
            for c in cases]}, indent=2, default=float))
    failed = [c.name for c in cases if c.failures]
    if args.keep is None:
        _leave_work_folder(folder, failed)
    honest = 0.02 <= float(figures["frac_beyond_2u"]) <= 0.10  # type: ignore[arg-type]
    ok = not failed and honest
    if not honest:
        print(f"microvib verify: stated uncertainty not honest: "
              f"{figures['frac_beyond_2u']:.3f} of the estimates beyond 2 u "
              "(expected 0.02-0.10)", file=sys.stderr)
    return 0 if ok else 1
