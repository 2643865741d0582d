"""`microvib recordings` and `microvib export`: listing, UFF58 round trip, CSV, exit codes."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.daq import cli
from microvib.daq.shell.export import export_uff58, read_uff58
from tests.daq.fakes import ENC, frf_h, frf_msg, make_service, results_msg, run_doc
from tests.daq.helpers import sensor_block


def _record(tmp_path: Path, with_frf: bool = True) -> Path:
    svc, link = make_service(tmp_path)
    if with_frf:
        link.deliver(link.keys.controller_frf, ENC.encode(frf_msg()))
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    link.deliver(link.keys.sensors, ENC.encode(sensor_block(0, 0, np.ones((250, 12)) * 0.01)))
    link.deliver(link.keys.controller_results, ENC.encode(results_msg()))
    link.deliver(link.keys.controller_run, run_doc("stop", 250, exit_status="abort",
                                                   reason="measurement invalid"))
    svc.tick(now_s=time.monotonic() + 5)  # the file closes once the run's blocks are in
    (path,) = (tmp_path / "runs").glob("*.h5")
    return path


def test_recordings_json_lists_runs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = _record(tmp_path)
    assert cli.command("recordings", ["--dir", str(tmp_path / "runs"), "--json"]) == 0
    (run,) = json.loads(capsys.readouterr().out)["runs"]
    assert run["path"] == str(path) and run["test"] == "paper-table5"
    assert (run["status"], run["reason"]) == ("abort", "measurement invalid")
    assert run["start"] and run["ticks"] == 250
    assert cli.command("recordings", ["--dir", str(tmp_path / "runs")]) == 0
    assert "abort" in capsys.readouterr().out


def test_uff58_export_reads_back_to_the_same_frf(tmp_path: Path) -> None:
    path = _record(tmp_path)
    out = tmp_path / "frf.uff"
    assert cli.command("export", [str(path), "--uff58", str(out)]) == 0
    freqs, h = read_uff58(out)
    assert_allclose(freqs, frf_msg().freqs_hz)
    assert np.array_equal(h, frf_h())  # binary UFF: bit-identical
    assert export_uff58(path, tmp_path / "a.uff", binary=False) == 36
    _, h_ascii = read_uff58(tmp_path / "a.uff")
    assert_allclose(h_ascii, frf_h(), rtol=1e-9)


def test_csv_export_of_line_results(tmp_path: Path) -> None:
    _record(tmp_path)
    out = tmp_path / "lines.csv"
    # by run uid prefix inside --dir
    assert cli.command("export", ["run-00", "--dir", str(tmp_path / "runs"),
                                  "--csv", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["axis"] for r in rows] == ["x", "rz"]
    assert float(rows[0]["target_op"]) == pytest.approx(3.0) and rows[0]["unit_op"] == "mg"
    assert float(rows[1]["actual_op"]) == pytest.approx(586.6)
    assert rows[1]["unit_op"] == "mrad/s^2" and rows[1]["unit"] == "rad/s^2"


def test_export_exit_codes(tmp_path: Path) -> None:
    path = _record(tmp_path, with_frf=False)
    assert cli.command("export", [str(path), "--uff58", str(tmp_path / "x.uff")]) == 1
    assert cli.command("export", ["nope", "--dir", str(tmp_path), "--csv", "x.csv"]) == 2
    assert cli.command("export", [str(path)]) == 2  # nothing asked for
    assert cli.command("recordings", ["--help"]) == 0
    assert cli.command("frobnicate", []) == 2

