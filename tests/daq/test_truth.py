"""The verification dataset: a simulated plant's true accel6 at O (SensorBlock.accel6_true)
recorded beside the raw channels and accel6, tick for tick, read back by both run-file
readers; absent for a plant that sends none (hardware). In-process DAQ on a fake link, fed
by the plant engineer's core Plant (the test may import both services)."""

from __future__ import annotations

import time
from pathlib import Path

import h5py
import numpy as np
from numpy.testing import assert_array_equal

from microvib.daq.shell.service import DaqService
from microvib.daq.shell.settings import DaqSettings
from microvib.master_ui import report_data
from microvib.plant_sim.core.info import plant_info
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import messages as m
from microvib.proto import runfile
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from tests.daq.fakes import FakeLink, run_doc

B = 250
ENC = Codec(object)


def _service(tmp_path: Path, info: m.PlantInfo) -> tuple[DaqService, FakeLink]:
    link = FakeLink()
    svc = DaqService(link, DaqSettings(recordings_dir=str(tmp_path / "runs")),  # type: ignore[arg-type]
                     info)
    svc.start()
    return svc, link


def _plant_blocks(n_blocks: int) -> tuple[m.PlantInfo, list[m.SensorBlock]]:
    """A noise-free ideal paper rig (linear plant: its channels read the rigid body exactly,
    as the DAQ's reduction assumes) under random leg forces: its sensor blocks."""
    rig = load_rig(None).ideal()
    plant = Plant(rig, "linear")
    rng = np.random.default_rng(11)
    volts, fapp = np.zeros((B, plant.n_channels)), np.zeros((B, 6))
    blocks = []
    for i in range(n_blocks):
        plant.step_block(i * B, rng.normal(scale=3.0, size=(B, 6)), volts, fapp)
        blocks.append(m.SensorBlock(
            seq=i, k0=i * B, n_ticks=B, n_channels=plant.n_channels,
            volts=pack(volts), force_applied_n=pack(fapp),
            accel6_true=pack(plant.accel_true[:B])))
    return plant_info(rig, "linear"), blocks


def _only_run(tmp_path: Path) -> Path:
    (summary,) = runfile.list_runs(tmp_path / "runs")
    assert summary.status == "success"
    return Path(summary.path)


def test_truth_is_recorded_tick_for_tick_with_accel6(tmp_path: Path) -> None:
    info, blocks = _plant_blocks(10)
    svc, link = _service(tmp_path, info)
    link.deliver(link.keys.sensors, ENC.encode(blocks[0]))  # before the run: not recorded
    link.deliver(link.keys.controller_run, run_doc("start", B + 40))  # cuts the 1st block
    for b in blocks[1:]:
        if b.seq == 9:  # the stop arrives first: the last block is cut to the run
            link.deliver(link.keys.controller_run,
                         run_doc("stop", 9 * B + 100, exit_status="success"))
        if b.seq != 5:  # a lost block: a gap in every stream
            link.deliver(link.keys.sensors, ENC.encode(b))
    link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
        seq=0, epoch=1, k0=10 * B, n_ticks=B,
        force_n=pack(np.zeros((B, 6))))))  # the drive stream has passed the stop
    svc.tick(now_s=time.monotonic() + 5)
    path = _only_run(tmp_path)
    with runfile.open_run(path) as f:
        ds = f["verification/accel6_true"]
        assert ds.dtype == np.float64 and ds.ndim == 2 and ds.shape[1] == 6
        assert ds.attrs["units"] == "m/s^2,m/s^2,m/s^2,rad/s^2,rad/s^2,rad/s^2"
        assert "absent for hardware" in ds.attrs["description"]
        k_t, truth = runfile.read_truth(f)
        k_s, _ = runfile.read_stream(f, "sensors")
        k_a, accel = runfile.read_stream(f, "accel6")
    expected_k = np.concatenate([np.arange(B + 40, 5 * B), np.arange(6 * B, 9 * B + 100)])
    assert_array_equal(k_t, expected_k)
    assert_array_equal(k_s, expected_k)
    assert_array_equal(k_a, expected_k)
    sent = {b.k0 + t: row for b in blocks
            for t, row in enumerate(b.accel6_true_array())}
    assert_array_equal(truth, np.array([sent[k] for k in expected_k]))
    scale = np.abs(truth).max(axis=0)
    assert np.all(scale > 0)
    rel = np.abs(accel - truth).max(axis=0) / scale
    assert np.all(rel < 1e-9), rel  # noise-free ideal rig: the reduction is exact
    ui_k, ui_truth = report_data.load_truth(path)
    assert_array_equal(ui_k, k_t)
    assert_array_equal(ui_truth, truth)


def test_no_truth_from_a_hardware_plant(tmp_path: Path) -> None:
    info, blocks = _plant_blocks(4)
    svc, link = _service(tmp_path, info)
    link.deliver(link.keys.controller_run, run_doc("start", 0))  # before any sensor block
    for b in blocks:
        hw = m.SensorBlock(seq=b.seq, k0=b.k0, n_ticks=b.n_ticks,
                           n_channels=b.n_channels, volts=b.volts)  # no accel6_true
        link.deliver(link.keys.sensors, ENC.encode(hw))
    link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
        seq=0, epoch=1, k0=4 * B, n_ticks=B,
        force_n=pack(np.zeros((B, 6))))))
    link.deliver(link.keys.controller_run, run_doc("stop", 4 * B, exit_status="success"))
    svc.tick(now_s=time.monotonic() + 5)
    path = _only_run(tmp_path)
    with h5py.File(path, "r") as f:
        assert "verification" not in f and f["accel6/k"].shape[0] == 4 * B
        assert runfile.read_truth(f) is None
    assert report_data.load_truth(path) is None
    # a later run of the same plant knows it sends none: the group is never created
    link.deliver(link.keys.controller_run, ENC.encode(m.RunDoc(
        kind="start", run_uid="run-0002", k=4 * B, test_name="t")))
    assert "verification" not in svc.recording.rec.f


def test_a_mis_sized_truth_is_counted_and_not_recorded(tmp_path: Path) -> None:
    info, blocks = _plant_blocks(2)
    svc, link = _service(tmp_path, info)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    bad = m.SensorBlock(**{f: getattr(blocks[0], f) for f in blocks[0].__struct_fields__
                           if f != "accel6_true"}, accel6_true=blocks[0].accel6_true[:-8])
    link.deliver(link.keys.sensors, ENC.encode(bad))
    link.deliver(link.keys.sensors, ENC.encode(blocks[1]))
    assert link.decode_errors[link.keys.sensors] == 1
    svc.recording.flush()
    _, truth = runfile.read_truth(svc.recording.rec.f)
    assert np.isnan(truth[:B]).all() and np.isfinite(truth[B:]).all()
