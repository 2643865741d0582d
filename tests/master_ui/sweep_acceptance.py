"""Issue 17's acceptance runs (minutes, not CI): `python -m tests.master_ui.sweep_acceptance
[--out DIR] [--only paper,light,notch,6axis]`.

Each case runs `microvib run ... --pace fast --json` on a private lab and checks the
recording with the test's own reduction and tracking filter (tests/master_ui/sweep_check):
- paper: sweep-5-300-log on the paper rig: |dev| <= 1 dB over the band, <= 0.5 dB away
  from the suspension modes (the zones the controller states in its sweep_pass events);
- light: sweep-5-300-log on the light payload (modes 5.5-11.7 Hz, 2 %): <= 1.5 dB
  through the modes, compression 0.5 (the presets' value);
- notch: z 10 mg 5-40 Hz on the light payload with a 0.15 N leg-force limit, which caps
  the drive through the 5.5-8 Hz modes and again above 17 Hz: the applied leg forces
  (/applied/force_n) within 5 % of the limit, the notched bands reported;
- 6axis: sweep-6axis on the paper rig;
- notch-response: z 10 mg 5-40 Hz on the light payload with response limits on z (10
  mg, falling to 4 mg over 12-16 Hz) and on the DAQ channel A1z (6 mg): each channel's
  amplitude, fitted independently (z from the checker's reduction, A1z from its raw
  volts), within 5 % of its limit, the notched bands reported;
- refine: the light payload driven from its model FRF with the legs 2 % too stiff, z
  1 mg 5-40 Hz up and down, without and with refine_frf: the first pass unchanged
  (0.05 dB), the second's largest |deviation| lower.
Prints one line per figure and writes DIR/acceptance.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from microvib.proto.sweepspec import SweepSpec, interpolate, load_any
from tests.master_ui.sweep_check import AXES, Check, check_recording, chirp_estimate, reduce_raw

NOTCH = """
mode = "sweep"
name = "notch-z"
start_hz = 5.0
end_hz = 40.0
rate_oct_min = 2.0
compression = 0.5
profile = [{ axis = "z", breakpoints = [{ freq_hz = 5.0, amp = 10.0 }] }]
notching = { leg_force_n = [{ freq_hz = 5.0, amp = 0.15 }] }
"""

NOTCH_RESPONSE = """
mode = "sweep"
name = "notch-response"
start_hz = 5.0
end_hz = 40.0
rate_oct_min = 2.0
compression = 0.5
profile = [{ axis = "z", breakpoints = [{ freq_hz = 5.0, amp = 10.0 }] }]
[[notching.response]]
channel = "z"
limit = [{ freq_hz = 5.0, amp = 10.0 }, { freq_hz = 12.0, amp = 10.0 },
         { freq_hz = 16.0, amp = 4.0 }]
[[notching.response]]
channel = "A1z"
limit = [{ freq_hz = 5.0, amp = 6.0 }]
"""
REFINE = """
mode = "sweep"
name = "refine-{on}"
start_hz = 5.0
end_hz = 40.0
rate_oct_min = 2.0
direction = "up-down"
compression = 0.5
alarm_db = 3.0
abort_db = 10.0
refine_frf = {on}
profile = [{{ axis = "z", breakpoints = [{{ freq_hz = 5.0, amp = 1.0 }}] }}]
"""
SPECS = {"notch.toml": NOTCH, "notch-response.toml": NOTCH_RESPONSE}

CASES: dict[str, tuple[str, str, float, float | None]] = {
    # name: (spec, rig, limit over the band dB, limit off the modes dB)
    "paper": ("sweep-5-300-log", "paper", 1.0, 0.5),
    "light": ("sweep-5-300-log", "light-payload", 1.5, None),
    "notch": ("notch.toml", "light-payload", 1.5, None),
    "6axis": ("sweep-6axis", "paper", 1.0, 0.5),
    "notch-response": ("notch-response.toml", "light-payload", 1.5, None),
}


def _in_zones(f: np.ndarray, zones: list[list[float]]) -> np.ndarray:
    near = np.zeros(len(f), bool)
    for lo, hi in zones:
        near |= (f >= lo) & (f <= hi)
    return near


def _applied_over_limit(path: Path, spec: SweepSpec, freq: np.ndarray, k0: np.ndarray,
                        n: int) -> float:
    """The largest applied leg force over the limit, in each profile window (the
    window's frequency from the independent estimate), as a ratio."""
    with h5py.File(path, "r") as f:
        force, k = np.asarray(f["applied/force_n"]), np.asarray(f["applied/k"])
    worst = 0.0
    for fc, ka in zip(freq, k0, strict=True):
        i = int(np.searchsorted(k, ka))
        seg = force[i:i + n]
        seg = seg[np.isfinite(seg).all(axis=1)]
        lim = float(interpolate(spec.notching.leg_force_n, np.array([fc]))[0])  # type: ignore[union-attr]
        if len(seg):
            worst = max(worst, float(np.abs(seg).max()) / lim)
    return worst


def _response_over_limit(path: Path, spec: SweepSpec, c: Check) -> dict[str, float]:
    """Every response limit's largest independent amplitude over its limit, over the
    profile windows (c's: its frequencies from the independent fit): an axis from the
    checker's own reduction, a DAQ channel from its raw volts alone."""
    assert spec.notching is not None
    with h5py.File(path, "r") as f:
        fs = float(f.attrs["tick_rate_hz"])
        names = [n.decode() for n in f["channels/name"][:]]
        sens = np.asarray(f["channels/sensitivity_v_per_m_s2"])
        volts, kv = np.asarray(f["sensors/volts"]), np.asarray(f["sensors/k"])
        ticks, acc = reduce_raw(f)
    out = {}
    for r in spec.notching.response:
        if r.channel in AXES:
            x, k = acc[:, AXES.index(r.channel)], ticks
        else:
            keep = kv >= 0
            x, k = volts[keep, names.index(r.channel)] / sens[names.index(r.channel)], kv[keep]
        worst = 0.0
        for fc, ka, n in zip(c.freq_hz, c.window_k0, c.window_n, strict=True):
            i = int(np.searchsorted(k, ka))
            beta = fc * np.log(2) * (spec.rate_oct_min or 0.0) / 60
            _, ph = chirp_estimate(x[i:i + n], fs, beta, fc)
            lim = float(interpolate(r.limit, np.array([fc]))[0]) * r.unit_si()
            worst = max(worst, abs(ph) / lim)
        out[r.channel] = worst
    return out


def run_case(name: str, out: Path) -> dict[str, Any]:
    spec_ref, rig, band_db, off_db = CASES[name]
    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    if spec_ref in SPECS:
        (work / spec_ref).write_text(SPECS[spec_ref])
    cmd = [sys.executable, "-m", "microvib.cli", "run", spec_ref, "--rig", rig, "--pace",
           "fast", "--json", "r.json", "--quiet"]
    proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=3600)
    doc = json.loads((work / "r.json").read_text())
    specs = {s.name: s for s in load_any(spec_ref if spec_ref not in SPECS
                                         else work / spec_ref)}
    figures: dict[str, Any] = {"exit": proc.returncode, "status": doc["status"],
                               "sweep": doc.get("sweep", {}), "axes": {}}
    ok = proc.returncode == 0
    for r in doc["runs"]:
        spec = specs[r["test"]]
        assert isinstance(spec, SweepSpec)
        path = work / r["recording"]
        with h5py.File(path, "r") as f:
            events = [json.loads(e["data_json"]) for e in f["events"][:]
                      if e["kind"] == b"sweep_pass"]
        zones = events[0].get("mode_zones_hz", []) if events else []
        notched = [(b["lo_hz"], b["hi_hz"]) for e in events for b in e["notched_bands"]]
        for p in spec.profile:
            c = check_recording(path, spec, p.axis)
            dev = c.dev_db()
            # notched where the controller lowered the reference (target / reference)
            in_notch = 20 * np.log10(c.notched_target / c.reference) < -0.1
            vs_target = 20 * np.log10(c.independent / c.notched_target)
            off = ~_in_zones(c.freq_hz, zones) & ~in_notch
            fig = {"test": spec.name, "points": len(dev),
                   "f_range_hz": [float(c.freq_hz.min()), float(c.freq_hz.max())],
                   "max_abs_dev_db": float(np.abs(dev[~in_notch]).max()) if
                   (~in_notch).any() else None,
                   "max_abs_dev_db_off_modes": float(np.abs(dev[off]).max()) if off.any()
                   else None,
                   "max_abs_dev_from_notched_reference_db": float(np.abs(vs_target).max()),
                   "max_abs_agreement_db": float(np.abs(c.agreement_db()).max()),
                   "median_abs_agreement_db": float(np.median(np.abs(c.agreement_db())))}
            ok &= fig["max_abs_dev_from_notched_reference_db"] <= band_db
            if off_db is not None and fig["max_abs_dev_db_off_modes"] is not None:
                ok &= fig["max_abs_dev_db_off_modes"] <= off_db
            if spec.notching is not None and spec.notching.response:
                fig["response_over_limit"] = _response_over_limit(path, spec, c)
                fig["notched_bands"] = notched
                ok &= max(fig["response_over_limit"].values()) <= 1.05 and bool(notched)
            if spec.notching is not None and spec.notching.leg_force_n:
                # from each point's window start over the longest window (conservative)
                ratio = _applied_over_limit(path, spec, c.freq_hz, c.window_k0,
                                            int(c.window_n.max()))
                fig["max_applied_force_over_limit"] = ratio
                fig["notched_bands"] = notched
                ok &= ratio <= 1.05 and bool(notched)
            figures["axes"][f"{spec.name}:{p.axis}"] = fig
    figures["ok"] = bool(ok)
    return figures


def _stiff_frf(work: Path, factor: float) -> Path:
    """The light payload's model FRF with its legs `factor` too stiff (a deliberately
    wrong FRF), over the refine case's band (1/48 octave)."""
    rig = (Path(__file__).parents[2] / "services/plant_sim/rigs/light-payload.toml"
           ).read_text()
    assert "stiffness_n_m = 15000.0" in rig
    (work / "stiff.toml").write_text(rig.replace("stiffness_n_m = 15000.0",
                                                 f"stiffness_n_m = {15000.0 * factor}"))
    freqs = ",".join(f"{f:.6g}" for f in np.geomspace(5.0, 40.0, 145))
    out = subprocess.run([sys.executable, "-m", "microvib.cli", "frf-model", "--rig",
                          "stiff.toml", "--freqs", freqs, "--json"], cwd=work,
                         capture_output=True, text=True, check=True, timeout=600)
    (work / "frf.json").write_text(out.stdout)
    return work / "frf.json"


def refine_case(out: Path) -> dict[str, Any]:
    """The light payload driven from an FRF 2 % too stiff, z 1 mg 5-40 Hz up and down,
    without and with refine_frf: per pass, the largest |deviation| of the independent
    estimate from the reference (dB). Refinement must leave the first pass as it is
    (within 0.05 dB) and lower the second."""
    work = out / "refine"
    work.mkdir(parents=True, exist_ok=True)
    frf = _stiff_frf(work, 1.02)
    figures: dict[str, Any] = {}
    for on in ("false", "true"):
        (work / f"refine-{on}.toml").write_text(REFINE.format(on=on))
        proc = subprocess.run(
            [sys.executable, "-m", "microvib.cli", "run", f"refine-{on}.toml", "--rig",
             "light-payload", "--frf", str(frf), "--pace", "fast", "--json",
             f"r-{on}.json", "--quiet"], cwd=work, capture_output=True, text=True,
            timeout=3600)
        doc = json.loads((work / f"r-{on}.json").read_text())
        (spec,) = load_any(work / f"refine-{on}.toml")
        assert isinstance(spec, SweepSpec)
        c = check_recording(work / doc["runs"][0]["recording"], spec, "z")
        dev = np.abs(c.dev_db())
        figures[on] = {"exit": proc.returncode, "status": doc["status"],
                       "max_abs_dev_db_per_pass": [float(dev[c.pass_index == p].max())
                                                   for p in np.unique(c.pass_index)],
                       "controller": [p["max_abs_dev_db"] for p in
                                      doc["sweep"]["z"]["passes"]],
                       "refine": doc["sweep"]["z"]["passes"][-1].get("refine")}
    plain, refined = (figures[k]["max_abs_dev_db_per_pass"] for k in ("false", "true"))
    figures["ok"] = bool(abs(refined[0] - plain[0]) <= 0.05 and refined[1] < plain[1])
    print("refine", json.dumps(figures), flush=True)
    return figures


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sweep_acceptance")
    p.add_argument("--out", type=Path, default=Path("sweep-acceptance"))
    p.add_argument("--only", default=",".join([*CASES, "refine"]))
    args = p.parse_args(argv)
    results = {}
    for name in args.only.split(","):
        if name == "refine":
            results[name] = refine_case(args.out)
            continue
        results[name] = run_case(name, args.out)
        for key, fig in results[name]["axes"].items():
            print(name, key, json.dumps(fig))
        print(name, "ok" if results[name]["ok"] else "FAILED", flush=True)
    (args.out / "acceptance.json").write_text(json.dumps(results, indent=2) + "\n")
    return 0 if all(r["ok"] for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
