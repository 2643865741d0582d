"""The CLI faces: exit codes and JSON formats."""

from __future__ import annotations

import json

import numpy as np

from microvib.plant_sim.cli import command
from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.core.rig import rig_to_toml
from microvib.plant_sim.rig_file import load_rig
from tests.plant_sim.conftest import paper_dict


def test_modes_json(capsys) -> None:
    assert command("modes", ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [m["dominant"] for m in out["modes"]] == ["x", "y", "rz", "z", "rx", "ry"]
    assert [m["n"] for m in out["modes"]] == [1, 2, 3, 4, 5, 6]
    assert abs(out["modes"][0]["freq_hz"] - 1.6473) < 0.0165
    assert out["modes"][0]["description"] == "Translation in the X-axis direction"


def test_frf_model_json(capsys) -> None:
    assert command("frf-model", ["--freqs", "10,100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    h = np.array(out["h_re"]) + 1j * np.array(out["h_im"])
    assert h.shape == (2, 6, 6) and out["discrete"]
    rig = load_rig().model_copy(update={"spread": load_rig().spread.model_copy(
        update={"enabled": False})})
    np.testing.assert_allclose(h, frf_model(rig, [10.0, 100.0]))
    assert command("frf-model", ["--freqs", "abc"]) == 2


def test_rig_show_and_check(tmp_path, capsys) -> None:
    assert command("rig", ["show"]) == 0
    assert 'name = "paper"' in capsys.readouterr().out
    good = tmp_path / "good.toml"
    good.write_text(rig_to_toml(load_rig()))
    assert command("rig", ["check", str(good)]) == 0
    d = paper_dict()
    d["body"]["mass_kg"] = -3.0
    bad = tmp_path / "bad.toml"
    from microvib.plant_sim.core import toml_out
    bad.write_text(toml_out.dumps(d))
    capsys.readouterr()
    assert command("rig", ["check", str(bad)]) == 1
    assert "body.mass_kg" in capsys.readouterr().err
    assert command("rig", ["check", str(tmp_path / "missing.toml")]) == 1
    assert command("rig", []) == 2
