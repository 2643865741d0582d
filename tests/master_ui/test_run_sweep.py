"""`microvib run` of a sweep on a private lab: results JSON, recording, independent check
from the raw channels, refusal before motion, abort band, determinism.

Short bands and fast rates keep each run to tens of emulated seconds; the full presets'
acceptance runs are `python -m tests.master_ui.sweep_acceptance` (figures in its output).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import pyuff

from microvib.proto.runfile import read_events, read_sweep
from microvib.proto.sweepspec import SweepSpec, load_any
from tests.master_ui.helpers import heavy_rig_frf
from tests.master_ui.sweep_check import check_recording

pytestmark = pytest.mark.integration

NEAR_MODES = """
mode = "sweep"
name = "near-modes"
start_hz = 5.0
end_hz = 8.0
rate_oct_min = 6.0
settle_s = 1.0
profile = [{ axis = "x", breakpoints = [{ freq_hz = 5.0, amp = 1.0 },
                                       { freq_hz = 8.0, amp = 2.0 }] }]
"""


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "microvib.cli", "run", *args, "--quiet"],
                          cwd=cwd, capture_output=True, text=True, timeout=400)


def test_sweep_json_recording_and_an_independent_estimate(tmp_path: Path) -> None:
    """5-8 Hz on x just above the paper rig's suspension modes (1.6-4.2 Hz): the JSON's
    figures, the recorded profile, and an estimate from the raw channels by the test's
    own reduction and tracking filter: within +/-1 dB of the reference everywhere and
    +/-0.5 dB away from the modes, the same as recorded to 0.1 dB."""
    (tmp_path / "s.toml").write_text(NEAR_MODES)
    out = _run(["s.toml", "--json", "r.json", "--html", "r.html"], tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["status"] == "pass" and doc["lines"] == []
    x = doc["sweep"]["x"]
    assert x["max_abs_dev_db"] < 1.0 and x["max_abs_dev_db_off_modes"] < 0.5
    assert x["notched_bands"] == [] and x["tests"] == ["near-modes"]
    assert "max |dev| dB" in out.stdout
    (spec,) = load_any(tmp_path / "s.toml")
    assert isinstance(spec, SweepSpec)
    path = tmp_path / doc["runs"][0]["recording"]
    check = check_recording(path, spec, "x")
    assert len(check.freq_hz) > 20
    assert np.abs(check.dev_db()).max() < 1.0
    # the first windows reach back into the settle, where the test's constant-rate chirp
    # model is off (0.06 dB); elsewhere the two agree to 1e-3 dB
    assert np.abs(check.agreement_db()).max() < 0.1
    assert np.median(np.abs(check.agreement_db())) < 2e-3
    assert check.freq_hz.min() < 5.05 and check.freq_hz.max() > 7.7
    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "success"
        (prof,) = read_sweep(f)
        assert [e for e in read_events(f) if e["kind"] == "sweep_pass"]
    assert prof["freq_hz"].shape == (len(check.freq_hz),)
    np.testing.assert_allclose(prof["actual"][:, 0], check.recorded)
    assert prof["from_hz"] == 5.0 and prof["to_hz"] == 8.0
    # the platform-to-channel transfer as UFF58: the x channels see x at about 1
    exp = subprocess.run([sys.executable, "-m", "microvib.cli", "export", str(path),
                          "--sweep-uff58", "t.uff"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert exp.returncode == 0, exp.stdout + exp.stderr
    sets = pyuff.UFF(str(tmp_path / "t.uff")).read_sets()
    assert len(sets) == 12 and all(s["ref_dir"] == 1 for s in sets)
    xs = [s for s in sets if s["rsp_dir"] == 1]
    assert xs and all(np.allclose(np.abs(s["data"]), 1.0, atol=0.03) for s in xs)
    np.testing.assert_allclose(xs[0]["x"], np.sort(prof["freq_hz"]))
    # the HTML report draws the profile
    html = (tmp_path / "r.html").read_text()
    assert 'alt="sweep profile"' in html and "off modes dB" in html


def test_a_reference_beyond_the_actuators_is_refused_before_motion(tmp_path: Path) -> None:
    (tmp_path / "big.toml").write_text(NEAR_MODES.replace("amp = 1.0", "amp = 800.0"))
    out = _run(["big.toml", "--json", "r.json"], tmp_path)
    assert out.returncode == 3, out.stdout + out.stderr
    assert "refused before identification (nothing moved)" in out.stderr
    assert "predicted peak force" in out.stderr and "model FRF" in out.stderr
    assert not list(tmp_path.glob("runs/*.h5"))


def test_abort_band_ramps_down_and_the_recording_reads(tmp_path: Path) -> None:
    """A drive from the model FRF of a 50 kg rig on the 39 kg one is ~2 dB high at 40 Hz;
    a loop too slow to remove it (compression 0.01) and a 1 dB abort band: ABORTED with
    the cause, exit 3, the recording closed with the partial profile."""
    heavy_rig_frf(tmp_path, "30,40,50")
    (tmp_path / "s.toml").write_text("""
mode = "sweep"
name = "abort"
start_hz = 35.0
end_hz = 45.0
rate_oct_min = 6.0
settle_s = 0.5
compression = 0.01
alarm_db = 0.5
abort_db = 1.0
profile = [{ axis = "x", breakpoints = [{ freq_hz = 35.0, amp = 5.0 }] }]
""")
    out = _run(["s.toml", "--frf", "heavy-frf.json", "--json", "r.json"], tmp_path)
    assert out.returncode == 3, out.stdout + out.stderr
    assert "abort ended ABORTED: abort band +/-1 dB: axis x" in out.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["status"] == "aborted"
    with h5py.File(tmp_path / doc["runs"][0]["recording"], "r") as f:
        assert f.attrs["status"] == "abort"
        assert "abort band" in str(f.attrs["reason"])
        drive = np.asarray(f["drive/force_n"])
        # the run ends with the abort's ramp: the last force is a cosine tail
        assert np.abs(drive[-1]).max() < 1e-3 * np.abs(drive).max()


def test_deterministic_in_fast_pacing(tmp_path: Path) -> None:
    spec = NEAR_MODES.replace("end_hz = 8.0", "end_hz = 6.0").replace("rate_oct_min = 6.0",
                                                                     "rate_oct_min = 12.0")
    docs = []
    for i in range(2):
        d = tmp_path / str(i)
        d.mkdir()
        (d / "s.toml").write_text(spec)
        out = _run(["s.toml", "--json", "r.json"], d)
        assert out.returncode == 0, out.stdout + out.stderr
        doc = json.loads((d / "r.json").read_text())
        with h5py.File(d / doc["runs"][0]["recording"], "r") as f:
            prof = read_sweep(f)
        docs.append((json.dumps(doc["sweep"], sort_keys=True),
                     [p["actual"].tobytes() for p in prof]))
    assert docs[0] == docs[1]
