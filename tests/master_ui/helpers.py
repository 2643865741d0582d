"""Synthetic rig descriptions, FRFs and recordings for the master_ui tests."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from microvib.master_ui.core.validation import FrfTable
from microvib.proto import messages as m
from microvib.proto.arrays import pack

H_TRANS, H_ROT = 0.1, 1.0  # |H| of the diagonal test FRF, (m/s^2)/N and (rad/s^2)/N


def plant_info(band=(5.0, 300.0), peak_force_n=45.0) -> m.PlantInfo:
    ch = [m.ChannelInfo(name=f"A{i}", position_m=[0.1, 0.0, 0.0], direction=[1.0, 0.0, 0.0],
                        sensitivity_v_per_m_s2=0.1, range_v=10.0, bits=24) for i in range(12)]
    return m.PlantInfo(rig="test", kind="sim", tick_rate_hz=5000,
                       channels=ch, limits=m.LegLimits(peak_force_n=peak_force_n,
                                                       continuous_force_n=16.0,
                                                       stroke_m=0.002, max_speed_m_s=0.05),
                       jacobian=m.pack_matrix(np.eye(6)), band_hz=list(band), watchdog_s=0.1,
                       rig_toml='name = "test"\n')


def diagonal_frf(freqs_hz=(20.0, 150.0, 300.0)) -> FrfTable:
    """H = diag(0.1, 0.1, 0.1, 1, 1, 1) at every line: leg j drives axis j only."""
    h = np.zeros((len(freqs_hz), 6, 6), dtype=complex)
    h[:, range(6), range(6)] = [H_TRANS] * 3 + [H_ROT] * 3
    return FrfTable(freqs_hz=np.asarray(freqs_hz, dtype=float), h=h)


def frf_msg(table: FrfTable, run_uid: str = "ident1") -> m.FrfMsg:
    n = table.freqs_hz.size
    return m.FrfMsg(run_uid=run_uid, method="stepped",
                    freqs_hz=table.freqs_hz.tolist(), h_re=pack(table.h.real),
                    h_im=pack(table.h.imag), cond=pack(np.full(n, 10.0)),
                    emulated_s=3.0)


TABLE5 = {"name": "table5", "lines": [
    {"freq_hz": 20.0, "x_mg": 3, "y_mg": 3, "z_mg": 3, "rx_mrad_s2": 300, "ry_mrad_s2": 500,
     "rz_mrad_s2": 600},
    {"freq_hz": 150.0, "x_mg": 3, "y_mg": 2, "z_mg": 1, "rx_mrad_s2": 350,
     "ry_mrad_s2": 400, "rz_mrad_s2": 450},
    {"freq_hz": 300.0, "x_mg": 1, "y_mg": 2, "z_mg": 3, "rx_mrad_s2": 400, "ry_mrad_s2": 400,
     "rz_mrad_s2": 400}]}


def write_recording(path: Path, spec: dict, fs: int = 5000, dwell_s: float = 2.0,
                    error: float = 0.004, run_uid: str = "run0001abcd") -> Path:
    """A run file in the DAQ's layout: accel6 with the spec's lines (+error), FRF, results."""
    from microvib.proto.testspec import AXIS_SCALE, TARGET_FIELDS

    n = int(3 * dwell_s * fs)
    k = np.arange(n, dtype=np.int64) + 1000
    t = k / fs
    accel = np.zeros((n, 6))
    rows = []
    for ln in spec["lines"]:
        f = ln["freq_hz"]
        for a, field in enumerate(TARGET_FIELDS):
            amp = ln.get(field, 0.0) * AXIS_SCALE[a]
            accel[:, a] += amp * (1 + error) * np.cos(2 * np.pi * f * t)
            rows.append((0, True, int(k[-1]), m.AXES[a].encode(), f, amp, amp * (1 + error),
                         0.0, 100 * error if amp else 0.0, 0.0, b"pass"))
    frf = diagonal_frf([ln["freq_hz"] for ln in spec["lines"]])
    result_dtype = np.dtype([("iteration", "<i4"), ("final", "?"), ("k", "<i8"),
                             ("axis", "S4"), ("freq_hz", "<f8"), ("target", "<f8"),
                             ("actual", "<f8"), ("phase_rad", "<f8"), ("error_pct", "<f8"),
                             ("offaxis_pct", "<f8"), ("status", "S8")])
    with h5py.File(path, "w") as f:
        f.attrs.update({"format": "microvib-run", "format_version": 1, "run_uid": run_uid,
                        "test_name": spec["name"], "rig": "test", "start_k": 1000,
                        "start_wall_time": "2026-01-01T00:00:00.000+00:00",
                        "tick_rate_hz": fs, "software_version": "0.1.0",
                        "spec_json": json.dumps(spec), "rig_toml": 'name = "test"\n',
                        "status": "success", "reason": ""})
        st = np.dtype([("status", "S16"), ("reason", "S256"), ("stop_k", "<i8"),
                       ("stop_wall_time", "S32")])
        f.create_group("run").create_dataset("status", data=np.array(
            [(b"success", b"", int(k[-1]), b"")], dtype=st))
        g = f.create_group("accel6")
        g.create_dataset("accel", data=accel)
        g.create_dataset("k", data=k)
        fr = f.create_group("frf")
        fr.create_dataset("freqs_hz", data=frf.freqs_hz)
        fr.create_dataset("h_re", data=frf.h.real)
        fr.create_dataset("h_im", data=frf.h.imag)
        fr.create_dataset("cond", data=np.full(frf.freqs_hz.size, 10.0))
        info = np.dtype([("run_uid", "S64"), ("method", "S32"), ("emulated_s", "<f8"),
                         ("count", "<i8")])
        fr.create_dataset("info", data=np.array([(b"ident", b"stepped", 3.0, 1)], dtype=info))
        f.create_dataset("results", data=np.array(rows, dtype=result_dtype))
    return path


PAPER_TOML = Path(__file__).parents[2] / "services" / "plant_sim" / "rigs" / "paper.toml"


def heavy_rig_frf(folder: Path, freqs_hz: str) -> Path:
    """The model FRF (JSON, `microvib frf-model`) of the paper rig made 50 kg instead of
    39 kg, at freqs_hz ("30,40,50"): a wrong FRF for the 39 kg rig. Writes heavy.toml and
    heavy-frf.json into folder; returns the FRF's path."""
    (folder / "heavy.toml").write_text(PAPER_TOML.read_text().replace("mass_kg = 39.0",
                                                                      "mass_kg = 50.0"))
    frf = subprocess.run([sys.executable, "-m", "microvib.cli", "frf-model", "--rig",
                          "heavy.toml", "--freqs", freqs_hz, "--json"], cwd=folder,
                         capture_output=True, text=True, timeout=120, check=True)
    path = folder / "heavy-frf.json"
    path.write_text(frf.stdout)
    return path
