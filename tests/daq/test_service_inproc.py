"""The DAQ service's callbacks, run in-process on a fake link: accel6 per sensor block,
health events, recording lifecycle, garbage, determinism, a 10-minute run's memory."""

from __future__ import annotations

import os
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.daq.shell.service import DaqService
from microvib.proto import messages as m
from microvib.proto import runfile
from microvib.proto.arrays import pack, view
from microvib.proto.codec import Codec
from tests.daq.fakes import FakeLink, frf_h, frf_msg, make_service, results_msg, run_doc
from tests.daq.helpers import (
    MG,
    rigid_motion,
    sensor_block,
    sensor_volts,
)

B = 250
ENC = Codec(object)
LINES = [(20.0, np.array([3, 3, 3, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.3, 0.5, 0.6]),
          [0.1] * 6), (150.0, np.array([3, 2, 1, 0, 0, 0]) * MG, [0.2] * 6)]


def volts_for(svc: DaqService, k0: int, n: int = B) -> np.ndarray:
    acc, w = rigid_motion(k0, n, LINES)
    return sensor_volts(svc.table, acc, w)


def feed(svc: DaqService, link: FakeLink, seq: int, k0: int, volts: np.ndarray) -> None:
    link.deliver(link.keys.sensors, ENC.encode(sensor_block(seq, k0, volts)))


def accel_blocks(link: FakeLink) -> list[m.Accel6Block]:
    codec = Codec(m.Accel6Block)
    return [codec.decode(p) for p in link.pubs[link.keys.accel6].payloads]


def test_one_accel6_block_per_sensor_block_on_the_same_ticks(tmp_path: Path) -> None:
    svc, link = make_service(tmp_path)
    for i in range(8):
        feed(svc, link, 100 + i, 5000 + i * B, volts_for(svc, 5000 + i * B))
    blocks = accel_blocks(link)
    assert [(b.seq, b.k0, b.n_ticks, b.source_seq) for b in blocks] == \
        [(i, 5000 + i * B, B, 100 + i) for i in range(8)]
    acc, _ = rigid_motion(5000 + 7 * B, B, LINES)
    assert_allclose(view(blocks[-1].accel, (B, 6)), acc, atol=1e-4)  # w x (w x r)
    assert all(b.valid and b.excluded_channels == [] and b.cond > 1 for b in blocks)


def test_same_sensor_bytes_give_the_same_accel6_bytes(tmp_path: Path) -> None:
    outs = []
    for run in range(2):
        svc, link = make_service(tmp_path / str(run))
        rng = np.random.default_rng(5)
        for i in range(20):
            v = volts_for(svc, i * B) + rng.normal(scale=1e-4, size=(B, 12))
            if i >= 10:
                v[:, 4] = 0.0  # a channel dies: the exclusion must be reproducible too
            feed(svc, link, i, i * B, v)
        outs.append(link.pubs[link.keys.accel6].payloads)
    assert outs[0] == outs[1]
    assert Codec(m.Accel6Block).decode(outs[0][-1]).excluded_channels == [4]


def test_garbage_on_every_key_is_counted_and_ignored(tmp_path: Path) -> None:
    svc, link = make_service(tmp_path)
    good = sensor_block(0, 0, volts_for(svc, 0))
    bad = [b"\x00garbage", ENC.encode(m.SensorBlock(**{**_fields(good), "schema": 99})),
           ENC.encode(m.SensorBlock(**{**_fields(good), "volts": good.volts[:-8]})),
           ENC.encode(sensor_block(0, 0, np.zeros((B, 5))))]  # wrong channel count
    for key in link.handlers:
        for payload in bad[:3]:
            link.deliver(key, payload)
    link.deliver(link.keys.sensors, bad[3])
    assert link.decode_errors[link.keys.sensors] == 4
    assert all(link.decode_errors[k] >= 3 for k in link.handlers)
    assert link.pubs.get(link.keys.accel6) is None or not link.pubs[link.keys.accel6].count
    svc.tick(now_s=1.0)
    status = Codec(m.DaqStatus).decode(link.pubs[link.keys.daq_status].last)
    assert status.decode_errors[link.keys.sensors] == 4


def _fields(s: m.SensorBlock) -> dict:
    return {f: getattr(s, f) for f in s.__struct_fields__}


def test_dead_channels_publish_events_and_invalid_blocks(tmp_path: Path) -> None:
    svc, link = make_service(tmp_path)
    for i in range(40):
        v = volts_for(svc, i * B)
        if i >= 10:
            v[:, 0] = 0.0
        if i >= 20:
            v[:, 1:6] = np.nan
        feed(svc, link, i, i * B, v)
    events = [Codec(m.Event).decode(p) for p in link.pubs[link.keys.events("daq")].payloads]
    kinds = [e.kind for e in events]
    assert kinds.count("channel_excluded") == 6 and "measurement_invalid" in kinds
    blocks = accel_blocks(link)
    assert blocks[15].valid and blocks[15].excluded_channels == [0]
    assert not blocks[-1].valid and blocks[-1].excluded_channels == [0, 1, 2, 3, 4, 5]
    svc.tick(now_s=1.0)
    status = Codec(m.DaqStatus).decode(link.pubs[link.keys.daq_status].last)
    assert not status.valid and status.excluded_channels == [0, 1, 2, 3, 4, 5]


def test_ui_products_after_run_start(tmp_path: Path) -> None:
    svc, link = make_service(tmp_path, spectrum_n_fft=4096)
    link.deliver(link.keys.controller_run,
                 run_doc("start", 0, metadata={"lines_hz": [20.0, 150.0]}))
    for i in range(24):
        feed(svc, link, i, i * B, volts_for(svc, i * B))
    svc.tick(now_s=10.0)
    lines = Codec(m.LinesMsg).decode(link.pubs[link.keys.daq_lines].last)
    assert [ln.freq_hz for ln in lines.lines] == [20.0, 150.0]
    assert lines.window_ticks == 5000 and lines.k_end == 24 * B
    assert_allclose(lines.lines[0].amplitude, LINES[0][1], rtol=1e-3, atol=1e-6)
    spec = Codec(m.SpectrumMsg).decode(link.pubs[link.keys.daq_spectrum].last)
    amp = spec.amplitude_array()
    assert amp[:, 3].max() == pytest.approx(0.3, rel=2e-3)
    stream = Codec(m.StreamMsg).decode(link.pubs[link.keys.daq_stream].last)
    assert stream.k0 % 5 == 0 and stream.n == 1000 and stream.decimation == 5


def test_recording_lifecycle_with_frf_results_and_events(tmp_path: Path) -> None:
    svc, link = make_service(tmp_path)
    feed(svc, link, 0, 0, volts_for(svc, 0))  # before the run: not recorded
    frf = frf_msg()
    link.deliver(link.keys.controller_frf, ENC.encode(frf))  # identified before the start
    link.deliver(link.keys.controller_run, run_doc(
        "start", B, spec_json='{"name": "x"}',
        metadata={"lines_hz": [20.0], "seeds": {"noise": 3}}))
    for i in range(1, 9):
        if i == 5:
            continue  # a lost block: recorded as a gap
        feed(svc, link, i, i * B, volts_for(svc, i * B))
        link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
            seq=i, epoch=1, k0=i * B, n_ticks=B, force_n=pack(np.ones((B, 6))))))
    link.deliver(link.keys.events("controller"), ENC.encode(m.Event(
        k=900, source="controller", kind="state", message="RUNNING")))
    link.deliver(link.keys.controller_results, ENC.encode(results_msg()))
    link.deliver(link.keys.controller_run, run_doc("stop", 9 * B, exit_status="success"))
    svc.tick(now_s=time.monotonic() + 5)  # the file closes once the run's blocks are in
    (summary,) = runfile.list_runs(tmp_path / "runs")
    assert (summary.status, summary.test, summary.ticks, summary.gaps) == \
        ("success", "paper-table5", 7 * B, 1)
    with runfile.open_run(summary.path) as f:
        assert f.attrs["spec_json"] == '{"name": "x"}' and f.attrs["seeds_json"]
        assert f.attrs["rig_toml"] and f["accel6/accel"].attrs["units"].startswith("m/s^2")
        for stream in ("sensors", "accel6", "drive"):
            acc = runfile.check_ticks(f, stream)
            assert acc["ok"] and acc["first"] == B and acc["gap_ticks"] == B
        _, h, _, info = runfile.read_frf(f)
        assert_allclose(h, frf_h()) and info["method"] == "stepped"
        assert [r["axis"] for r in runfile.read_results(f)] == ["x", "rz"]
        kinds = {e["kind"] for e in runfile.read_events(f)}
        assert {"state", "recording_opened"} <= kinds
        _, x = runfile.read_stream(f, "sensors")
        assert_allclose(x[:B], volts_for(svc, B))
        assert "applied" not in f


def test_blocks_past_the_stop_that_come_before_its_document_are_not_kept(
        tmp_path: Path) -> None:
    # The streams and the stop document come on different threads: a block past the stop
    # can be taken, even written by a flush, before the document says where the run ended.
    # The file still holds exactly the run's ticks [start, stop), in every stream.
    svc, link = make_service(tmp_path)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    stop_k = 6 * B + 100  # inside block 6
    for i in range(9):
        feed(svc, link, i, i * B, volts_for(svc, i * B))
        link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
            seq=i, epoch=1, k0=i * B, n_ticks=B, force_n=pack(np.ones((B, 6))))))
        if i == 7:
            svc.tick(now_s=time.monotonic() + 2)  # a flush: block 7 is on disk
    link.deliver(link.keys.controller_run, run_doc("stop", stop_k, exit_status="success"))
    svc.tick(now_s=time.monotonic() + 5)
    (summary,) = runfile.list_runs(tmp_path / "runs")
    assert (summary.status, summary.ticks) == ("success", stop_k)
    with runfile.open_run(summary.path) as f:
        for stream in ("sensors", "accel6", "drive"):
            k, x = runfile.read_stream(f, stream)
            assert (k[0], k[-1], len(k), len(x)) == (0, stop_k - 1, stop_k, stop_k), stream
            blocks = f[f"{stream}/blocks"][()]
            assert len(blocks) == 7 and blocks[-1]["n_rows"] == 100, stream
            assert runfile.check_ticks(f, stream)["ok"], stream
        assert len(f["accel6/excluded"]) == 7
        _, x = runfile.read_stream(f, "sensors")
        assert_allclose(x[-100:], volts_for(svc, 6 * B)[:100])


def test_close_on_sigterm_and_on_lost_controller(tmp_path: Path) -> None:
    svc, link = make_service(tmp_path)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    feed(svc, link, 0, 0, volts_for(svc, 0))
    svc.close("terminated", "SIGTERM")
    (s,) = runfile.list_runs(tmp_path / "runs")
    assert (s.status, s.reason) == ("terminated", "SIGTERM")
    _, link2 = make_service(tmp_path / "b")
    link2.deliver(link2.keys.controller_run, run_doc("start", 0))
    import zenoh
    link2.presence[0](type("S", (), {"kind": zenoh.SampleKind.DELETE})())
    (s2,) = runfile.list_runs(tmp_path / "b" / "runs")
    assert (s2.status, s2.reason) == ("fault", "controller lost")


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def test_ten_minute_run_bounded_memory_every_tick_once(tmp_path: Path) -> None:
    """Acceptance: 10 emulated minutes recorded with RSS growth < 50 MB; the file reopens
    with every tick exactly once (raw channels, accel6, drive)."""
    svc, link = make_service(tmp_path, keep=False)
    n_blocks = 10 * 60 * m.TICK_RATE_HZ // B
    volts = volts_for(svc, 0)  # 250 ticks = whole periods of 20 and 150 Hz: seamless repeat
    force = pack(np.full((B, 6), 0.5))
    feed(svc, link, 0, 0, volts)
    link.deliver(link.keys.controller_run, run_doc("start", B))
    rss0 = 0.0
    for i in range(1, n_blocks + 1):
        if i == 2000:
            rss0 = _rss_mb()  # after the buffers, caches and compiled code have settled
        svc.on_sensors(sensor_block(i, i * B, volts))
        svc.on_drive(m.DriveBlock(seq=i, epoch=1, k0=i * B, n_ticks=B,
                                  force_n=force))
        if i % 2000 == 0:
            svc.tick(now_s=float(i))  # flushes
    growth = _rss_mb() - rss0
    link.deliver(link.keys.controller_run, run_doc("stop", (n_blocks + 1) * B,
                                                   exit_status="success"))
    svc.tick(now_s=time.monotonic() + 5)
    print(f"RSS growth {growth:.1f} MB")
    assert growth < 50, f"RSS grew {growth:.1f} MB"
    (s,) = runfile.list_runs(tmp_path / "runs")
    with h5py.File(s.path, "r") as f:
        for stream in ("sensors", "accel6", "drive"):
            acc = runfile.check_ticks(f, stream)
            assert acc == {"rows": n_blocks * B, "first": B, "last": (n_blocks + 1) * B - 1,
                           "gap_ticks": 0, "ok": 1}
        assert f["accel6/blocks"].shape == (n_blocks,)
        assert np.all(f["accel6/blocks"]["valid"])


def test_a_plant_that_comes_back_with_other_channels_gets_a_new_reduction(
        tmp_path: Path) -> None:
    """A hardware swap or another rig: the DAQ follows the plant's new description; a run
    being recorded ends with the cause; identical channels change nothing."""
    from tests.daq.helpers import plant_info, triax_channels

    svc, link = make_service(tmp_path)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    feed(svc, link, 0, 0, volts_for(svc, 0))
    pipe = svc.pipe
    svc.reconfigure(plant_info(triax_channels(), rig="same"))
    assert svc.pipe is pipe and svc.recording.rec is not None and svc.info.rig == "same"
    wider = triax_channels(radius_m=0.2, angles_deg=(0, 90, 180, 270, 30))
    svc.reconfigure(plant_info(wider, rig="wider"))
    assert svc.table.n_channels == 15 and svc.recording.rec is None
    closed = [e for e in _events(link) if e.kind == "recording_closed"]
    assert closed and "plant changed its channels" in closed[-1].message
    feed(svc, link, 1, B, volts_for(svc, B))  # the new table's 15 channels
    acc, _ = rigid_motion(B, B, LINES)
    last = accel_blocks(link)[-1]
    assert last.valid and last.k0 == B
    assert_allclose(last.accel_array(), acc, atol=1e-4)


def test_a_plant_whose_channels_cannot_span_six_dof_makes_accel6_invalid(
        tmp_path: Path) -> None:
    from tests.daq.helpers import plant_info, triax_channels

    svc, link = make_service(tmp_path)
    flat = [c for c in triax_channels() if c.name.endswith("z")]  # four z channels only
    svc.reconfigure(plant_info(flat, rig="flat"))
    refused = [e for e in _events(link) if e.kind == "plant_refused"]
    assert refused and "flat" in refused[0].message and refused[0].severity == "error"
    feed(svc, link, 0, 0, volts_for(svc, 0))  # still 12 channels on the wire: not trusted
    last = accel_blocks(link)[-1]
    assert not last.valid and not np.any(last.accel_array())
    svc.reconfigure(plant_info(triax_channels(), rig="good again"))
    feed(svc, link, 1, B, volts_for(svc, B))
    assert accel_blocks(link)[-1].valid


def _events(link: FakeLink) -> list[m.Event]:
    codec = Codec(m.Event)
    return [codec.decode(p) for p in link.pubs[link.keys.events("daq")].payloads]


def test_sensor_blocks_before_the_plant_description_are_kept_in_order_and_bounded() -> None:
    from microvib.daq.shell.service import SensorHandoff

    link = FakeLink()
    handoff = SensorHandoff(link, max_ticks=10 * B)  # type: ignore[arg-type]
    blocks = [sensor_block(i, i * B, np.zeros((B, 12))) for i in range(12)]
    for b in blocks:
        link.deliver(link.keys.sensors, ENC.encode(b))
    got: list[m.SensorBlock] = []
    handoff.connect(got.append)
    assert handoff.dropped == 2 and [b.seq for b in got] == list(range(2, 12))  # oldest go
    link.deliver(link.keys.sensors, ENC.encode(sensor_block(12, 12 * B, np.zeros((B, 12)))))
    assert [b.seq for b in got][-1] == 12  # straight through once connected
