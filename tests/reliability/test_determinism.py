"""Determinism: `microvib run paper-table5 --pace fast --json` twice gives the same results
JSON and the same recorded data (every HDF5 dataset's contents), apart from fields that are
wall-clock times or identities of one process by design:

- results JSON: timing.wall_s (wall-clock duration of the run);
- run files: the attributes start_wall_time / stop_wall_time and run/status stop_wall_time
  (wall clock); the attribute `rig` and metadata_json's `rig` (the lab's private Zenoh rig
  key, a fresh random one per `microvib run` so that two labs never meet); the drive
  `epoch` (drive/blocks.epoch, sensors/ and applied/blocks.drive_epoch: the controller
  process's start time in ms, so that a plant can tell a restarted controller); the message and
  data of the DAQ's recording_* events (they carry the file path, named after the wall-clock
  start). File names carry the wall-clock start too.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.reliability.kit import run_paper_table5

pytestmark = pytest.mark.integration
WALL_ATTRS = {"start_wall_time", "stop_wall_time", "rig"}
PROCESS_FIELDS = {("drive/blocks", "epoch"), ("sensors/blocks", "drive_epoch"),
                  ("applied/blocks", "drive_epoch"), ("verification/blocks", "drive_epoch"),
                  ("run/status", "stop_wall_time")}


def _run(tmp_path: Path, name: str) -> tuple[dict, list[Path]]:
    return run_paper_table5(tmp_path / name)


def _events(ds: h5py.Dataset) -> list[tuple]:
    rows = []
    for e in ds[()]:
        ours = e["source"] == b"daq" and e["kind"].startswith(b"recording_")
        rows.append((int(e["k"]), e["source"], e["kind"], e["severity"],
                     b"" if ours else e["message"], b"" if ours else e["data_json"]))
    return sorted(rows)  # arrival order across services is not part of the data


def _compare(a: Path, b: Path) -> list[str]:
    """Names of everything that differs between two run files (beyond the exclusions)."""
    diffs: list[str] = []
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        names_a, names_b = [], []
        fa.visititems(lambda n, o: names_a.append(n) if isinstance(o, h5py.Dataset) else None)
        fb.visititems(lambda n, o: names_b.append(n) if isinstance(o, h5py.Dataset) else None)
        if names_a != names_b:
            return [f"datasets {sorted(set(names_a) ^ set(names_b))}"]
        for name in names_a:
            x, y = fa[name][()], fb[name][()]
            if name == "events":
                if _events(fa[name]) != _events(fb[name]):
                    diffs.append(name)
            elif x.shape != y.shape:
                diffs.append(f"{name} shape {x.shape} != {y.shape}")
            elif x.dtype.names:
                diffs += [f"{name}.{f}" for f in x.dtype.names
                          if (name, f) not in PROCESS_FIELDS and not np.array_equal(x[f], y[f])]
            elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                diffs.append(name)
        for key in set(fa.attrs) | set(fb.attrs):
            va, vb = fa.attrs.get(key), fb.attrs.get(key)
            if key == "metadata_json":
                va, vb = ({k: v for k, v in json.loads(s).items() if k != "rig"}
                          for s in (va, vb))
            if key not in WALL_ATTRS and not np.array_equal(np.asarray(va, dtype=object),
                                                            np.asarray(vb, dtype=object)):
                diffs.append(f"attr {key}")
    return diffs


def test_the_same_fast_run_twice_gives_the_same_results_and_recordings(tmp_path: Path) -> None:
    (res_a, files_a), (res_b, files_b) = _run(tmp_path, "a"), _run(tmp_path, "b")
    wall = (res_a["timing"].pop("wall_s"), res_b["timing"].pop("wall_s"))
    assert res_a == res_b, "results JSON differs beyond timing.wall_s"
    assert len(res_a["lines"]) == 18 and wall[0] > 0
    assert len(files_a) == len(files_b) == 2  # identification and test
    for a, b in zip(files_a, files_b, strict=True):
        assert a.name.split("_", 1)[1] == b.name.split("_", 1)[1]  # same run uid
        assert _compare(a, b) == [], (a.name, b.name)
        with h5py.File(a, "r") as f:  # a complete run: every stream covers [start, stop)
            start, stop = int(f.attrs["start_k"]), int(f.attrs["stop_k"])
            for stream in ("sensors", "accel6", "drive"):
                k = f[f"{stream}/k"][()]
                assert k[0] == start and k[-1] == stop - 1 and len(k) == stop - start, stream
