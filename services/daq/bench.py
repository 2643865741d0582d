"""DAQ benchmarks (`microvib bench --only daq`): per-block costs of the hot path.

Keys (microseconds of wall time per sensor block of B ticks, 12 channels, unless noted):
- daq_us_per_block_b250: core pipeline only (health scan + reduction), B = 250.
- daq_us_per_block_b250_ch{12,24,48}: the same with 4, 8 and 16 triaxial sensors (cost
  growth with the channel count).
- daq_us_per_block_b5: the same at B = 5 (realtime pacing).
- daq_hot_path_us_per_block_b250: the service callback without zenoh: decode the sensor
  block, pipeline, encode and hand over the accel6 block, ring buffer.
- daq_record_us_per_block_b250: the same plus a drive block, both recorded to HDF5
  (flushes included, one per 1000 blocks), i.e. the DAQ's own per-block work while a run
  is recorded (zenoh's delivery and publishing cost come on top: about 100-200 us per
  block pair in the DAQ process on this machine).
- daq_blocks_per_s_recording: 1e6 / daq_record_us_per_block_b250 (the lab needs ~2000).
- daq_ui_tick_ms: one UI update (lines of Table 5, 8192-point spectrum, stream, status).
- daq_rt_block_max_ms_b25, daq_rt_block_p999_ms_b25, daq_rt_blocks_over_2ms_b25: a
  recorded realtime run's sensor path: a sensor and a drive block of B = 25 (with applied
  force and truth) every 5 ms on absolute deadlines while the service ticks on another
  thread (flushes every 0.5 s, UI products), handling time per block pair, ms; blocks over
  2 ms, count (in 10 s, 4 s with --quick). A flush held the lock for ~6 ms (before its
  writes left the lock: 29-31 blocks over 2 ms in 20 s, max 9.5 ms).
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections import Counter
from types import SimpleNamespace
from typing import Any

import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.pipeline import Accel6Pipeline
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.keys import Keys


def _channels(n_sensors: int = 4) -> list[m.ChannelInfo]:
    """n_sensors triaxial accelerometers on a 0.12 m circle (4: the paper rig's 12 channels)."""
    out = []
    for s, ang in enumerate(45.0 + 360.0 * np.arange(n_sensors) / n_sensors):
        a = np.deg2rad(ang)
        pos = [float(0.12 * np.cos(a)), float(0.12 * np.sin(a)), 0.0]
        for i, axis in enumerate("xyz"):
            d = [0.0, 0.0, 0.0]
            d[i] = 1.0
            out.append(m.ChannelInfo(name=f"A{s + 1}{axis}", position_m=pos, direction=d,
                                     sensitivity_v_per_m_s2=0.10197, range_v=10.0, bits=24,
                                     noise_density_m_s2_rthz=5e-6))
    return out


def _info() -> m.PlantInfo:
    return m.PlantInfo(rig="bench", kind="bench", tick_rate_hz=m.TICK_RATE_HZ,
                       channels=_channels(),
                       limits=m.LegLimits(peak_force_n=45, continuous_force_n=16,
                                          stroke_m=2e-3, max_speed_m_s=0.015),
                       jacobian=m.pack_matrix(np.eye(6)), band_hz=[5.0, 300.0], watchdog_s=0.1)


def _volts(n: int, seed: int = 0, n_channels: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / m.TICK_RATE_HZ
    base = np.sin(2 * np.pi * 20 * t)[:, None] * rng.uniform(0.01, 0.1, n_channels)[None, :]
    return base + rng.normal(scale=3e-5, size=(n, n_channels))


def _time_per_call(fn: Any, n: int) -> float:
    fn(0)  # warm-up (numba compiles or loads its cache)
    t0 = time.perf_counter()
    for i in range(1, n + 1):
        fn(i)
    return (time.perf_counter() - t0) / n * 1e6


def _pipeline_us(block: int, n: int, n_sensors: int = 4) -> float:
    pipe = Accel6Pipeline(ChannelTable.from_channels(_channels(n_sensors)))
    volts = _volts(block, n_channels=3 * n_sensors)
    return _time_per_call(lambda i: pipe.process(i * block, volts), n)


class _NullPub:
    def put(self, payload: bytes) -> None:
        pass


class _NullLink:
    """Enough of `Link` for DaqService without zenoh: publishers that drop everything."""

    def __init__(self) -> None:
        self.keys = Keys("bench")
        self.decode_errors: Counter[str] = Counter()

    def publisher(self, key: str, *, express: bool = False) -> _NullPub:
        return _NullPub()

    def subscribe(self, key: str, codec: Any, handler: Any, *, in_order: bool = False) -> Any:
        return SimpleNamespace(undeclare=lambda: None)

    def watch_presence(self, key: str, handler: Any, *, in_order: bool = False) -> Any:
        return SimpleNamespace(undeclare=lambda: None)

    def count_error(self, key: str, exc: Exception) -> None:
        self.decode_errors[key] += 1


def _service(tmp: str) -> Any:
    from microvib.daq.shell.service import DaqService
    from microvib.daq.shell.settings import DaqSettings

    svc = DaqService(_NullLink(), DaqSettings(recordings_dir=tmp), _info())  # type: ignore[arg-type]
    svc.start()
    return svc


def _service_us(n: int, record: bool) -> tuple[float, float]:
    enc, dec = Codec(object), Codec(m.SensorBlock)
    volts = _volts(250)
    force = np.full((250, 6), 0.3)
    with tempfile.TemporaryDirectory() as tmp:
        svc = _service(tmp)
        if record:
            svc.on_run(m.RunDoc(kind="start", run_uid="bench", k=0,
                                test_name="bench", metadata={"lines_hz": [20.0, 150.0, 300.0]}))

        def one(i: int) -> None:
            payload = enc.encode(m.SensorBlock.of(seq=i, k0=i * 250, volts=volts))
            svc.on_sensors(dec.decode(payload))
            if record:
                svc.on_drive(m.DriveBlock.of(seq=i, epoch=1, k0=i * 250, force_n=force))
                if i % 1000 == 0:
                    svc.tick(now_s=float(i))  # a flush every 1000 blocks: every 0.5 s of
                    # wall time (the default flush interval) at the lab's 2000 blocks/s

        us = _time_per_call(one, n)
        t0 = time.perf_counter()
        svc.products.set_lines((20.0, 150.0, 300.0))
        svc.tick(now_s=1e9)
        ui_ms = (time.perf_counter() - t0) * 1e3
        svc.close("terminated", "bench")
    return us, ui_ms


def _realtime_recording(duration_s: float) -> dict[str, float]:
    """A recorded realtime stream's handling times (see the module's keys)."""
    b, n = 25, round(duration_s * m.TICK_RATE_HZ / 25)
    enc, dec = Codec(object), Codec(m.SensorBlock)
    volts, force = _volts(b), np.full((b, 6), 0.3)
    payloads = [enc.encode(m.SensorBlock.of(seq=i, k0=i * b, volts=volts,
                                            force_applied_n=force, accel6_true=force))
                for i in range(n)]  # made beforehand: the loop times the DAQ alone
    drives = [m.DriveBlock.of(seq=i, epoch=1, k0=i * b, force_n=force) for i in range(n)]
    took = np.empty(n)
    with tempfile.TemporaryDirectory() as tmp:
        svc = _service(tmp)
        svc.on_run(m.RunDoc(kind="start", run_uid="bench", k=0, test_name="bench",
                            metadata={"lines_hz": [20.0]}))
        stop = threading.Event()

        def ticker() -> None:  # the service's main loop
            while not stop.wait(0.05):
                svc.tick()
        thread = threading.Thread(target=ticker, name="daq-bench-tick")
        thread.start()
        deadline = time.perf_counter()
        try:
            for i in range(n):
                deadline += b / m.TICK_RATE_HZ
                time.sleep(max(0.0, deadline - time.perf_counter()))
                t0 = time.perf_counter()
                svc.on_sensors(dec.decode(payloads[i]))
                svc.on_drive(drives[i])
                took[i] = time.perf_counter() - t0
        finally:
            stop.set()
            thread.join()
        svc.close("terminated", "bench")
    ms = took * 1e3
    return {"daq_rt_block_max_ms_b25": float(ms.max()),
            "daq_rt_block_p999_ms_b25": float(np.percentile(ms, 99.9)),
            "daq_rt_blocks_over_2ms_b25": float((ms > 2.0).sum())}


def run_bench(quick: bool = False) -> dict[str, float]:
    n = 500 if quick else 4000
    hot, ui_ms = _service_us(n, record=False)
    rec, _ = _service_us(n, record=True)
    return {
        "daq_us_per_block_b250": _pipeline_us(250, n),
        # cost growth with the sensor set: 4, 8 and 16 triaxial sensors
        **{f"daq_us_per_block_b250_ch{3 * s}": _pipeline_us(250, n, s) for s in (4, 8, 16)},
        "daq_us_per_block_b5": _pipeline_us(5, n),
        "daq_hot_path_us_per_block_b250": hot,
        "daq_record_us_per_block_b250": rec,
        "daq_blocks_per_s_recording": 1e6 / rec,
        "daq_ui_tick_ms": ui_ms,
    } | _realtime_recording(4.0 if quick else 10.0)
