"""A sweep's profile in the recording: one /sweep/pass_NNN dataset per pass, filled by the
pass's complete profile (not the live increments), read back by proto.runfile.read_sweep
(and files recorded before /sweep still read from /results), exported as CSV."""

from __future__ import annotations

import csv
import time
from pathlib import Path

import h5py
import numpy as np
from numpy.testing import assert_allclose

from microvib.daq import cli
from microvib.proto import messages as m
from microvib.proto.runfile import open_run, read_sweep
from microvib.proto.sweepspec import SweepSpec
from tests.daq.fakes import ENC, make_service
from tests.daq.helpers import MG, sensor_block

SPEC = SweepSpec.model_validate({
    "mode": "sweep", "name": "s", "start_hz": 10.0, "end_hz": 40.0, "rate_oct_min": 4.0,
    "direction": "up-down",
    "profile": [{"axis": "z", "breakpoints": [{"freq_hz": 10.0, "amp": 2.0}]}],
    "notching": {"leg_force_n": [{"freq_hz": 10.0, "amp": 0.5}],
                 "response": [{"channel": "ry", "limit": [{"freq_hz": 10.0, "amp": 1.0}]}]}})


def profile_msg(index: int, n: int, live: bool, seed: int) -> m.ResultsMsg:
    """Pass `index`'s profile of n points (z swept; values from a seeded generator)."""
    rng = np.random.default_rng(seed)
    f = np.geomspace(10.0, 40.0, n)
    actual, notch = rng.uniform(1.5, 2.5, n) * MG, np.where(f > 20.0, 0.5, 1.0)
    lines = [m.LineResult(axis=a, freq_hz=float(f[i]),
                          target=float(2.0 * MG * notch[i]) if a == "z" else 0.0,
                          actual=float(actual[i]) if a == "z" else 1e-5, phase_rad=0.1 * i,
                          error_pct=0.0, offaxis_pct=0.0, status="pass", uncertainty=1e-6,
                          window_s=0.5, window_k0=1000 * i)
             for i in range(n) for a in m.AXES]
    ref = np.zeros((n, 6))
    ref[:, 2] = 2.0 * MG
    extra = m.SweepProfile.of(
        reference=ref, notch=notch, leg_force_n=rng.uniform(0.1, 0.5, (n, 6)),
        limit_names=["leg_force", "ry"], limit_units=["N", "rad/s^2"],
        limit_value=rng.uniform(0.0, 1e-3, (n, 2)), limit=np.full((n, 2), 5e-4), live=live)
    return m.ResultsMsg(run_uid="run-0001", test_name="s", k=100 + 20 * index + n,
                        iteration=index, lines=lines, final=index == 1 and not live,
                        estimator=("sweep live: " if live else "") + "sweep", sweep=extra)


def record(tmp_path: Path) -> tuple[Path, list[m.ResultsMsg]]:
    svc, link = make_service(tmp_path)
    link.deliver(link.keys.controller_run, ENC.encode(m.RunDoc(
        kind="start", run_uid="run-0001", k=0, test_name="s",
        spec_json=SPEC.model_dump_json())))
    link.deliver(link.keys.sensors, ENC.encode(sensor_block(0, 0, np.ones((250, 12)) * 0.01)))
    sent = [profile_msg(0, 3, True, 1), profile_msg(0, 7, False, 2),
            profile_msg(1, 2, True, 3), profile_msg(1, 5, False, 4)]
    for msg in sent:
        link.deliver(link.keys.controller_results, ENC.encode(msg))
        if msg.sweep is not None and not msg.sweep.live:
            f0, f1 = SPEC.passes()[msg.iteration]
            link.deliver(link.keys.events("controller"), ENC.encode(m.Event(
                k=msg.k, source="controller", kind="sweep_pass", message="pass",
                data={"pass": msg.iteration, "from_hz": f0, "to_hz": f1})))
    link.deliver(link.keys.controller_run, ENC.encode(m.RunDoc(
        kind="stop", run_uid="run-0001", k=250, test_name="s", exit_status="success")))
    svc.tick(now_s=time.monotonic() + 5)
    (path,) = (tmp_path / "runs").glob("*.h5")
    return path, [sent[1], sent[3]]


def test_one_dataset_per_pass_holds_the_complete_profile(tmp_path: Path) -> None:
    path, complete = record(tmp_path)
    with h5py.File(path, "r") as f:
        assert sorted(f["sweep"]) == ["pass_000", "pass_001"]
        assert f["sweep/pass_000"].shape == (7,) and f["sweep/pass_001"].shape == (5,)
        assert_allclose(f["sweep"].attrs["passes_hz"], [[10.0, 40.0], [40.0, 10.0]])
    with open_run(path) as f:
        passes = read_sweep(f)
    assert [p["pass"] for p in passes] == [0, 1]
    for p, msg in zip(passes, complete, strict=True):
        assert msg.sweep is not None
        extra = msg.sweep.arrays()
        n = msg.sweep.n
        assert_allclose(p["freq_hz"], [msg.lines[6 * i].freq_hz for i in range(n)])
        assert_allclose(p["actual"], np.reshape([ln.actual for ln in msg.lines], (n, 6)))
        assert_allclose(p["target"], np.reshape([ln.target for ln in msg.lines], (n, 6)))
        assert_allclose(p["reference"], extra["reference"])
        assert_allclose(p["leg_force_n"], extra["leg_force_n"])
        assert list(p["notched"]) == list(extra["notch"] < 1.0)
        assert sorted(p["limits"]) == ["leg_force", "ry"]
        assert p["limits"]["ry"]["unit"] == "rad/s^2"
        assert_allclose(p["limits"]["ry"]["value"], extra["limit_value"][:, 1])
        assert_allclose(p["limits"]["leg_force"]["limit"], extra["limit"][:, 0])
        assert (p["from_hz"], p["to_hz"]) == SPEC.passes()[p["pass"]]


def test_a_file_without_sweep_datasets_reads_from_results(tmp_path: Path) -> None:
    path, _complete = record(tmp_path)
    with h5py.File(path, "r") as f:
        new = read_sweep(f)
    with h5py.File(path, "a") as f:  # as recorded before /sweep existed
        del f["sweep"]
    with open_run(path) as f:
        old = read_sweep(f)
    assert [p["pass"] for p in old] == [0, 1]
    for a, b in zip(old, new, strict=True):
        for key in ("freq_hz", "target", "actual", "uncertainty", "phase_rad", "window_k0"):
            assert_allclose(a[key], b[key])
        assert a["summary"] == b["summary"] and a["summary"]["pass"] == a["pass"]
        assert "limits" not in a  # what /results never held


def test_sweep_csv_export(tmp_path: Path) -> None:
    path, _complete = record(tmp_path)
    out = tmp_path / "profile.csv"
    assert cli.command("export", [str(path), "--sweep-csv", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    # per point: z (the swept axis: it has a target) and the two limit channels
    assert len(rows) == 3 * (7 + 5)
    z = [r for r in rows if r["channel"] == "z"]
    assert float(z[0]["reference_op"]) == 2.0 and z[0]["unit_op"] == "mg"
    ry = [r for r in rows if r["channel"] == "ry"]
    assert ry[0]["unit_op"] == "mrad/s^2" and float(ry[0]["limit_op"]) == 0.5
