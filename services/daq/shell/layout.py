"""The layout of a run file (HDF5), shared by the writer, the reader and the exporters.

    /                      attrs: format, format_version, run_uid, test_name, rig, start_k,
                           start_wall_time, tick_rate_hz, software_version, spec_json,
                           rig_toml, metadata_json, seeds_json, lines_hz, session (the
                           controller session whose ticks every row counts); at clean close
                           also status, reason, stop_k, stop_wall_time
    /run/status            (1,) STATUS: "running" until closed, then the exit status
    /channels/*            the channel table (name, position_m, direction, sensitivity, ...)
    /reduction/matrix_v    (6, C) the reduction in use at start; attrs cond
    /sensors/volts         (n, C) V          /sensors/k (n,) tick of each row
    /sensors/blocks        (nb,) SENSOR_BLOCK: one row per block received
    /applied/force_n, k, blocks  (n, 6) N: forces the actuators produced (only when the
                           plant reported them when the run started; NaN rows where absent)
    /accel6/accel          (n, 6) m/s^2 x3, rad/s^2 x3;  /accel6/k;  /accel6/blocks;
    /accel6/excluded       (nb,) field `excluded` (C,) bool: channels excluded per block
    /drive/force_n         (n, 6) N;  /drive/k;  /drive/blocks
    /verification/accel6_true, k, blocks  (n, 6) m/s^2 x3, rad/s^2 x3: the true noise-free
                           acceleration at O from a simulated plant (SensorBlock.accel6_true),
                           rows and k exactly as /sensors (NaN rows where a block had none);
                           absent for hardware (a clean close removes it when no block
                           carried truth)
    /gaps                  (ng,) GAP: missing ticks [k_start, k_end) per stream
    /events                (ne,) EVENT from every service
    /frf/freqs_hz, h_re, h_im, cond, coherence, info   the last identified FRF
    /results               (nr,) RESULT: line results (every iteration, `final` marks the last):
                           per axis and line target, actual, error, off-axis, the
                           controller's status, its standard uncertainty and the fit's
                           window (window_k0, window_s)

Every tick appears at most once per stream (`k` strictly increasing); missing ticks are
rows of /gaps. The file is written in SWMR mode, so after a crash it opens (with
`swmr=True`, which `reader.open_run` does) and holds everything up to the last flush.
"""

from __future__ import annotations

import numpy as np

FORMAT = "microvib-run"
FORMAT_VERSION = 1
ACCEL_COLUMNS = "x,y,z,rx,ry,rz"
ACCEL_UNITS = "m/s^2,m/s^2,m/s^2,rad/s^2,rad/s^2,rad/s^2"
LEG_COLUMNS = "leg1,leg2,leg3,leg4,leg5,leg6"
TRUTH_GROUP = "verification"
TRUTH_NAME = "accel6_true"
TRUTH_DESCRIPTION = ("true noise-free acceleration at O from a simulated plant; absent for "
                     "hardware")

STATUS = np.dtype([("status", "S16"), ("reason", "S256"), ("stop_k", "<i8"),
                   ("stop_wall_time", "S32")])
SENSOR_BLOCK = np.dtype([("seq", "<i8"), ("k0", "<i8"), ("n_ticks", "<i4"), ("row", "<i8"),
                         ("n_rows", "<i4"), ("saturated_legs", "u1"), ("endstop_legs", "u1"),
                         ("watchdog_tripped", "?"), ("free_running", "?"),
                         ("drive_epoch", "<i8")])
ACCEL_BLOCK = np.dtype([("seq", "<i8"), ("source_seq", "<i8"), ("k0", "<i8"),
                        ("n_ticks", "<i4"), ("row", "<i8"), ("n_rows", "<i4"), ("valid", "?"),
                        ("cond", "<f8")])
DRIVE_BLOCK = np.dtype([("seq", "<i8"), ("epoch", "<i8"), ("k0", "<i8"), ("n_ticks", "<i4"),
                        ("row", "<i8"), ("n_rows", "<i4"), ("realtime", "?")])
GAP = np.dtype([("stream", "S16"), ("k_start", "<i8"), ("k_end", "<i8")])
EVENT = np.dtype([("k", "<i8"), ("source", "S32"), ("kind", "S64"), ("severity", "S8"),
                  ("message", "S512"), ("data_json", "S2048")])
RESULT = np.dtype([("iteration", "<i4"), ("final", "?"), ("k", "<i8"), ("axis", "S4"),
                   ("freq_hz", "<f8"), ("target", "<f8"), ("actual", "<f8"),
                   ("phase_rad", "<f8"), ("error_pct", "<f8"), ("offaxis_pct", "<f8"),
                   ("status", "S12"), ("uncertainty", "<f8"), ("window_s", "<f8"),
                   ("window_k0", "<i8"), ("window_taper", "S8")])
FRF_INFO = np.dtype([("run_uid", "S64"), ("method", "S32"), ("emulated_s", "<f8"),
                     ("count", "<i8")])

STREAMS = ("sensors", "accel6", "drive")


def fixed(text: str, size: int) -> bytes:
    """UTF-8 bytes cut to fit a fixed-length field of `size` bytes (never mid-character)."""
    raw = text.encode("utf-8")
    if len(raw) <= size:
        return raw
    return raw[:size].decode("utf-8", errors="ignore").encode("utf-8")
