"""Typed settings of the DAQ process (TOML sections = field names; env MICROVIB_DAQ_<FIELD>)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from microvib.daq.core.health import HealthSettings
from microvib.proto import realtime as rt
from microvib.proto.messages import TICK_RATE_HZ
from microvib.proto.settings import Frozen, LinkSettings


class RecordingSettings(Frozen):
    """How runs are written. flush_interval_s: wall-clock seconds between HDF5 flushes (what
    a SIGKILL can lose at most); buffer_ticks: rows held per stream before a write;
    chunk_ticks: HDF5 chunk length in ticks; compression applies to the sample datasets;
    chunk_cache_bytes: HDF5's chunk cache of each sample dataset, bytes (0: none, the
    streams write whole chunks straight to the file, each row copied once, and a flush
    writes only the buffered tail; with gzip compression give it at least a chunk);
    close_linger_s: after a run's stop document, wall seconds to wait at most for its
    blocks still in flight (up to the stop tick) before the file is closed.
    min_free_mb: free space the recordings folder must keep, MB: a run does not start
    recording below it, and a recording stops cleanly (its file as of the last flush) when
    the next write would take the disk below it; reserve_mb: a file of that size kept
    beside each open recording and given back on a failed write, so that the file can
    still be closed with a consistent index."""

    enabled: bool = True
    flush_interval_s: Annotated[float, Field(gt=0, le=1.0)] = 0.5
    buffer_ticks: Annotated[int, Field(ge=1, le=1_000_000)] = 25_000
    chunk_ticks: Annotated[int, Field(ge=64, le=1_000_000)] = 5000
    chunk_cache_bytes: Annotated[int, Field(ge=0, le=1 << 30)] = 0
    compression: Literal["none", "gzip"] = "none"
    close_linger_s: Annotated[float, Field(gt=0, le=60)] = 2.0
    min_free_mb: Annotated[float, Field(ge=0, le=1e6)] = 64.0
    reserve_mb: Annotated[float, Field(ge=0, le=1024)] = 1.0


class DaqSettings(Frozen):
    """Settings of the DAQ process.

    recordings_dir: where run files go. ui_rate_hz: wall-clock rate of lines, spectrum,
    stream and status. cond_max: a channel set with a larger condition number counts as not
    spanning six DOF; cond_warn: above it, an event warns at start. Windows in emulated s.
    """

    link: LinkSettings = LinkSettings()
    recordings_dir: str = "./runs"
    ui_rate_hz: Annotated[float, Field(gt=0, le=50)] = 5.0
    plant_info_timeout_s: Annotated[float, Field(gt=0, le=600)] = 60.0
    health: HealthSettings = HealthSettings()
    cond_max: Annotated[float, Field(gt=1, le=1e12)] = 1e6
    cond_warn: Annotated[float, Field(gt=1, le=1e12)] = 1e3
    lines_window_s: Annotated[float, Field(gt=0, le=60)] = 1.0
    lines_taper: Literal["rect", "hann"] = "hann"
    lines_harmonics: Annotated[int, Field(ge=1, le=5)] = 3
    spectrum_n_fft: Annotated[int, Field(ge=64, le=262_144)] = 8192
    spectrum_window: Literal["flattop", "hann", "boxcar"] = "flattop"
    stream_decimation: Annotated[int, Field(ge=1, le=1000)] = 5
    stream_window_s: Annotated[float, Field(gt=0, le=60)] = 1.0
    ring_s: Annotated[float, Field(gt=0, le=600)] = 20.0
    recording: RecordingSettings = RecordingSettings()
    # SCHED_FIFO, locked memory, 1 ns timer slack in realtime runs (proto/realtime.py)
    realtime: rt.RealtimeSettings = rt.RealtimeSettings()

    @model_validator(mode="after")
    def _ring_holds_windows(self) -> DaqSettings:
        need_s = max(self.lines_window_s, self.stream_window_s,
                     self.spectrum_n_fft / TICK_RATE_HZ)
        if self.ring_s < need_s:
            raise ValueError(f"ring_s: must be at least {need_s:g} s to hold the line, "
                             f"spectrum and stream windows (got {self.ring_s:g})")
        return self
