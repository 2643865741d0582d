"""`microvib run`: usage errors without a lab, and real runs on a private lab."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from microvib.master_ui.shell import run_cli
from tests.master_ui.helpers import heavy_rig_frf


@pytest.mark.parametrize("argv", [
    ["no-such-preset"], ["paper-table5", "--iterate", "50"],
    ["paper-table5", "--rig", "/nonexistent.toml"], ["paper-table5", "--pace", "warp"], [],
])
def test_usage_and_spec_errors_exit_2(argv, capsys) -> None:
    assert run_cli.command("run", argv) == 2
    assert capsys.readouterr().err


def test_invalid_spec_file_names_the_field(tmp_path, capsys) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('name = "bad"\n[[lines]]\nfreq_hz = 0.0\nx_mg = 1.0\n')
    assert run_cli.command("run", [str(spec)]) == 2
    assert "lines.0.freq_hz" in capsys.readouterr().err


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "microvib.cli", "run", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=240)


@pytest.mark.integration
def test_table5_json_csv_html(tmp_path) -> None:
    out = _run(["paper-table5", "--json", "r.json", "--csv", "r.csv", "--html", "r.html"],
               tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["test"] == "table5" and len(doc["lines"]) == 18
    assert max(abs(x["error_pct"]) for x in doc["lines"]) <= 1.0
    assert {x["unit"] for x in doc["lines"]} == {"mg", "mrad/s^2"}
    assert doc["identification"]["method"] == "stepped"
    assert doc["identification"]["emulated_s"] > 0
    assert doc["timing"]["emulated_s"] > doc["timing"]["wall_s"] > 0
    assert "18/18 pass" in out.stdout and "[1/1] table5" in out.stderr
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 19
    html = (tmp_path / "r.html").read_text()
    assert html.count("data:image/png") == 3 and "table5" in html  # time, spectrum, FRF


@pytest.mark.integration
def test_alarm_then_abort_rows(tmp_path) -> None:
    """A drive from a model FRF of a 50 kg rig on the 39 kg one misses 40 Hz by ~28 %:
    row 1 ends DONE outside its alarm band (ALARM), row 2 crosses its abort band: exit 3,
    the JSON still holds row 1 with its status and the run's."""
    heavy_rig_frf(tmp_path, "40")
    (tmp_path / "two.toml").write_text("""
[defaults]
ramp_s = 0.2
settle_s = 0.5
dwell_s = 0.5

[[rows]]
name = "alarm"
alarm_pct = 5.0
abort_pct = 60.0
lines = [{ freq_hz = 40.0, x_mg = 20.0 }]

[[rows]]
name = "abort"
alarm_pct = 5.0
abort_pct = 15.0
lines = [{ freq_hz = 40.0, x_mg = 20.0 }]
""")
    out = _run(["two.toml", "--frf", "heavy-frf.json", "--json", "r.json"], tmp_path)
    assert out.returncode == 3, out.stdout + out.stderr
    assert "abort ended ABORTED" in out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert [x["axis"] for x in doc["lines"]][:1] == ["x"]
    assert doc["lines"][0]["status"] == "alarm" and doc["status"] == "aborted"
    assert "ALARM" in out.stdout


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "microvib.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=240)


@pytest.mark.integration
def test_two_runs_in_one_folder_have_their_own_ids_reports_and_exports(tmp_path) -> None:
    """Run uids are time-based plus a random part: two runs of the same preset in one
    folder never share one, sort by start, and `report`/`export` find each by its uid; a
    prefix both share is refused with both listed. `--units si` prints SI units."""
    uids = []
    for n, units in ((1, "operator"), (2, "si")):
        out = _run(["paper-table5", "--quiet", "--json", f"r{n}.json", "--units", units],
                   tmp_path)
        assert out.returncode == 0, out.stdout + out.stderr
        doc = json.loads((tmp_path / f"r{n}.json").read_text())
        (run,) = doc["runs"]
        assert run["test"] == "table5" and f"run {run['run_uid']}: table5" in out.stdout
        uids.append(run["run_uid"])
        units_seen = {x["unit"] for x in doc["lines"]}
        assert units_seen == ({"mg", "mrad/s^2"} if units == "operator"
                              else {"m/s^2", "rad/s^2"}), units_seen
    assert uids[0] != uids[1] and uids[0] < uids[1], uids
    assert "m/s^2" in out.stdout and "rad/s^2" in out.stdout
    for uid in uids:
        rep = _cli(["report", uid, "-o", f"{uid}.html"], tmp_path)
        assert rep.returncode == 0, rep.stderr
        assert uid in (tmp_path / f"{uid}.html").read_text()
        exp = _cli(["export", uid, "--dir", "runs", "--csv", f"{uid}.csv"], tmp_path)
        assert exp.returncode == 0, exp.stderr
        assert len((tmp_path / f"{uid}.csv").read_text().splitlines()) == 19
    common = uids[0][:4]  # the year: every run of this folder
    amb = _cli(["report", common], tmp_path)
    assert amb.returncode == 2 and "runs match" in amb.stderr
    assert all(uid in amb.stderr for uid in uids), amb.stderr
