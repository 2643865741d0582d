"""`microvib run --frf FILE`: drive from a given (model) FRF instead of identifying.

The paper's argument on the real lab: with the legs 10 % stiffer than the nominal rig, the
drive from `microvib frf-model --json` of the nominal rig misses a 5 Hz line by far more
than the drive from the FRF identified on the rig.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from microvib.master_ui.shell import run_cli
from microvib.plant_sim import cli as plant_cli
from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.core.rig import rig_to_toml
from microvib.plant_sim.rig_file import load_rig


def _model_json(tmp_path: Path, capsys, freqs: str = "5,6") -> Path:
    assert plant_cli.command("frf-model", ["--freqs", freqs, "--json"]) == 0
    path = tmp_path / "model.json"
    path.write_text(capsys.readouterr().out)
    return path


def test_frf_model_json_loads_as_the_model(tmp_path, capsys) -> None:
    msg = run_cli.load_frf_json(_model_json(tmp_path, capsys))
    assert msg.method == "model" and msg.freqs_hz == [5.0, 6.0]
    h = (np.frombuffer(msg.h_re, "<f8") + 1j * np.frombuffer(msg.h_im, "<f8")).reshape(2, 6, 6)
    rig = load_rig(None)
    nominal = rig.model_copy(update={"spread": rig.spread.model_copy(update={"enabled": False})})
    np.testing.assert_allclose(h, frf_model(nominal, [5.0, 6.0]), rtol=1e-12)


def test_frf_usage_errors_exit_2(tmp_path, capsys) -> None:
    model = _model_json(tmp_path, capsys)
    assert run_cli.command("run", ["paper-table5", "--frf", str(model), "--identify",
                                   "stepped"]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"freqs_hz": [5.0], "h_re": [[1.0]], "h_im": [[0.0]]}))
    assert run_cli.command("run", ["paper-table5", "--frf", str(bad)]) == 2
    assert "n x 6 x 6" in capsys.readouterr().err


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "microvib.cli", "run", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=240)


@pytest.mark.integration
def test_stiffer_rig_model_frf_misses_identified_does_not(tmp_path, capsys) -> None:
    rig = load_rig(None)
    stiff = rig.model_copy(update={"name": "paper-stiff10", "legs": rig.legs.model_copy(
        update={"stiffness_n_m": rig.legs.stiffness_n_m * 1.1})})
    (tmp_path / "stiff.toml").write_text(rig_to_toml(stiff))
    model = _model_json(tmp_path, capsys)
    (tmp_path / "rx5.toml").write_text(
        'name = "rx5"\nramp_s = 2.0\nsettle_s = 3.0\ndwell_s = 2.0\nabort_pct = 100.0\n'
        'identification = { level = 0.2, settle_s = 4.0, periods = 20 }\n'
        '[[lines]]\nfreq_hz = 5.0\nrx_mrad_s2 = 400.0\n')
    errs = {}
    for how, extra in (("model", ["--frf", str(model)]), ("identified", [])):
        out = _run(["rx5.toml", "--rig", "stiff.toml", "--json", f"{how}.json", *extra],
                   tmp_path)
        assert out.returncode in (0, 1), out.stdout + out.stderr
        doc = json.loads((tmp_path / f"{how}.json").read_text())
        assert doc["identification"]["method"] == ("model" if how == "model" else "stepped")
        errs[how] = max(abs(x["error_pct"]) for x in doc["lines"])
    print("10 % stiffer legs, rx 5 Hz 400 mrad/s^2: error %", errs)
    assert errs["model"] > 10.0 and errs["identified"] < 0.5
