"""Determinism: `microvib run paper-table5 --pace fast --json` twice gives the same results
JSON and the same recorded data (every HDF5 dataset's contents), apart from fields that are
wall-clock times or identities of one process by design:

- results JSON: timing.wall_s (wall-clock duration of the run);
- run files: the attributes start_wall_time / stop_wall_time and run/status stop_wall_time
  (wall clock); the attribute `rig` and metadata_json's `rig` (the lab's private Zenoh rig
  key, a fresh random one per `microvib run` so that two labs never meet); the drive
  `epoch` (drive/blocks.epoch, sensors/ and applied/blocks.drive_epoch: the controller
  process's start time in ms, so that a plant can tell a restarted controller) and the
  attribute `session` (the controller process's random session id); the message and
  data of the DAQ's recording_* events (they carry the file path, named after the wall-clock
  start). File names carry the wall-clock start too.
- the run uids (time-based plus a random part by design, so that no two runs share one:
  issue 13) wherever they appear (results JSON `runs`, run file attributes, FRF info,
  event texts): compared with each run's uid replaced by its place in the run.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.reliability.kit import run_paper_table5

pytestmark = pytest.mark.integration
WALL_ATTRS = {"start_wall_time", "stop_wall_time", "rig", "session"}
UID_PLACEHOLDER = "<run {}>"
PROCESS_FIELDS = {("drive/blocks", "epoch"), ("sensors/blocks", "drive_epoch"),
                  ("applied/blocks", "drive_epoch"), ("verification/blocks", "drive_epoch"),
                  ("run/status", "stop_wall_time")}


def _run(tmp_path: Path, name: str) -> tuple[dict, list[Path]]:
    return run_paper_table5(tmp_path / name)


def _mask(value: object, uids: list[str]) -> object:
    """`value` with each run uid replaced by its placeholder (bytes, str, arrays of them)."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "SUO":
        return np.array([_mask(v, uids) for v in value.ravel()], dtype=object)
    if isinstance(value, bytes):
        return _mask(value.decode("utf-8", "replace"), uids)
    if isinstance(value, str):
        for i, uid in enumerate(uids):
            value = value.replace(uid, UID_PLACEHOLDER.format(i))
    return value


def _events(ds: h5py.Dataset, uids: list[str]) -> list[tuple]:
    rows = []
    for e in ds[()]:
        ours = e["source"] == b"daq" and e["kind"].startswith(b"recording_")
        rows.append((int(e["k"]), e["source"], e["kind"], e["severity"],
                     "" if ours else _mask(e["message"], uids),
                     "" if ours else _mask(e["data_json"], uids)))
    return sorted(rows)  # arrival order across services is not part of the data


def _uids(files: list[Path]) -> list[str]:
    out = []
    for path in files:
        with h5py.File(path, "r") as f:
            out.append(str(f.attrs["run_uid"]))
    return out


def _compare(a: Path, b: Path, uids_a: list[str], uids_b: list[str]) -> list[str]:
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
                if _events(fa[name], uids_a) != _events(fb[name], uids_b):
                    diffs.append(name)
            elif x.shape != y.shape:
                diffs.append(f"{name} shape {x.shape} != {y.shape}")
            elif x.dtype.names:
                diffs += [f"{name}.{f}" for f in x.dtype.names
                          if (name, f) not in PROCESS_FIELDS and not np.array_equal(
                              _mask(x[f], uids_a), _mask(y[f], uids_b))]
            elif not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                diffs.append(name)
        for key in set(fa.attrs) | set(fb.attrs):
            va, vb = fa.attrs.get(key), fb.attrs.get(key)
            if key == "metadata_json":
                va, vb = ({k: v for k, v in json.loads(s).items() if k != "rig"}
                          for s in (va, vb))
            va, vb = _mask(va, uids_a), _mask(vb, uids_b)
            if key not in WALL_ATTRS and not np.array_equal(np.asarray(va, dtype=object),
                                                            np.asarray(vb, dtype=object)):
                diffs.append(f"attr {key}")
    return diffs


def test_the_same_fast_run_twice_gives_the_same_results_and_recordings(tmp_path: Path) -> None:
    (res_a, files_a), (res_b, files_b) = _run(tmp_path, "a"), _run(tmp_path, "b")
    wall = (res_a["timing"].pop("wall_s"), res_b["timing"].pop("wall_s"))
    runs = (res_a.pop("runs"), res_b.pop("runs"))
    assert res_a == res_b, "results JSON differs beyond timing.wall_s and the run uids"
    assert [r["test"] for r in runs[0]] == [r["test"] for r in runs[1]] == ["table5"]
    assert runs[0][0]["run_uid"] != runs[1][0]["run_uid"]  # unique by design
    assert len(res_a["lines"]) == 18 and wall[0] > 0
    assert len(files_a) == len(files_b) == 2  # identification and test
    uids_a, uids_b = _uids(files_a), _uids(files_b)
    assert not set(uids_a) & set(uids_b)
    for a, b in zip(files_a, files_b, strict=True):
        assert a.name.rsplit("-", 1)[1] == b.name.rsplit("-", 1)[1]  # same test
        assert _compare(a, b, uids_a, uids_b) == [], (a.name, b.name)
        with h5py.File(a, "r") as f:  # a complete run: every stream covers [start, stop)
            start, stop = int(f.attrs["start_k"]), int(f.attrs["stop_k"])
            for stream in ("sensors", "accel6", "drive"):
                k = f[f"{stream}/k"][()]
                assert k[0] == start and k[-1] == stop - 1 and len(k) == stop - start, stream
