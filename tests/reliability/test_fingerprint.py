"""Behaviour pinned across refactors: `microvib run paper-table5 --pace fast` against a
fingerprint stored in tests/reliability/paper_table5_fingerprint.json.

The fingerprint holds, per recorded sample dataset and for the results JSON's lines, a SHA-256
of the bytes and a few weighted sums. On the machine that made it (same CPU model and numpy),
the digests must match exactly: byte-identical data. Elsewhere the compiled kernels may round
in another order (FMA, vector width), so the weighted sums must agree to 1e-9 of the
magnitude of their terms, which still fails on any change of behaviour (a changed sample
moves a sum far more than that).

Regenerate only after a deliberate change of behaviour:
    MICROVIB_UPDATE_FINGERPRINT=1 pytest tests/reliability/test_fingerprint.py
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from tests.reliability.kit import run_paper_table5

pytestmark = pytest.mark.integration
STORED = Path(__file__).with_name("paper_table5_fingerprint.json")
# Sample data and results, not identities: the file names, run ids, epochs and wall times
# are per run by design (see test_determinism.py).
DATASETS = ("sensors/volts", "sensors/k", "accel6/accel", "accel6/k", "drive/force_n",
            "applied/force_n", "verification/accel6_true", "frf/h_re", "frf/h_im",
            "frf/freqs_hz", "frf/cond", "reduction/matrix_v")
RESULT_FIELDS = ("iteration", "k", "freq_hz", "target", "actual", "phase_rad", "error_pct",
                 "offaxis_pct", "uncertainty", "window_s", "window_k0")
LINE_KEYS = ("axis", "freq_hz", "target", "actual", "error_pct", "offaxis_pct", "status",
             "uncertainty")


def _machine() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    cpu = next((ln.split(":", 1)[1].strip() for ln in text.splitlines()
                if ln.startswith("model name")), "")
    return f"{platform.machine()} {cpu} numpy {np.__version__}"


def _sums(x: np.ndarray) -> list[float]:
    """Weighted sums that any changed sample moves: plain, squared, and ramp-weighted."""
    v = np.nan_to_num(np.asarray(x, dtype=np.float64).ravel())
    ramp = np.linspace(1.0, 2.0, v.size) if v.size else v
    return [float(v.sum()), float((v * v).sum()), float((v * ramp).sum())]


def _scales(x: np.ndarray) -> list[float]:
    """What each of `_sums` is made of in magnitude (the sum of the terms' absolute
    values): the tolerance of a sum whose terms cancel (a zero-mean signal) scales with
    its terms, not with the sum itself."""
    v = np.abs(np.nan_to_num(np.asarray(x, dtype=np.float64).ravel()))
    ramp = np.linspace(1.0, 2.0, v.size) if v.size else v
    return [float(v.sum()), float((v * v).sum()), float((v * ramp).sum())]


def _digest(x: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest()


def fingerprint(results: dict[str, Any], files: list[Path]) -> dict[str, Any]:
    lines = [[line[key] for key in LINE_KEYS] for line in results["lines"]]
    line_values = np.array([r[1:4] + r[4:6] + r[7:8] for r in lines], dtype=float)
    out: dict[str, Any] = {"machine": _machine(), "status": results["status"],
                           "lines": {"digest": hashlib.sha256(json.dumps(lines).encode())
                                     .hexdigest(),
                                     "sums": _sums(line_values),
                                     "scales": _scales(line_values)},
                           "files": []}
    for path in files:
        entry: dict[str, Any] = {}
        with h5py.File(path, "r") as f:
            for name in DATASETS:
                x = f[name][()]
                entry[name] = {"shape": list(x.shape), "digest": _digest(x), "sums": _sums(x),
                               "scales": _scales(x)}
            rows = f["results"][()]
            for field in RESULT_FIELDS:
                x = rows[field]
                entry[f"results.{field}"] = {"shape": list(x.shape), "digest": _digest(x),
                                             "sums": _sums(x), "scales": _scales(x)}
        out["files"].append(entry)
    return out


def _differences(now: dict[str, Any], stored: dict[str, Any], exact: bool) -> list[str]:
    diffs = [] if now["status"] == stored["status"] else ["status"]
    pairs = [("lines", now["lines"], stored["lines"])]
    if len(now["files"]) != len(stored["files"]):
        return [*diffs, f"{len(now['files'])} run files, stored {len(stored['files'])}"]
    for i, (a, b) in enumerate(zip(now["files"], stored["files"], strict=True)):
        pairs += [(f"file {i} {name}", a[name], b.get(name, {})) for name in a]
    for label, a, b in pairs:
        if a.get("shape") != b.get("shape"):
            diffs.append(f"{label}: shape {a.get('shape')} != {b.get('shape')}")
        elif exact and a["digest"] != b["digest"]:
            diffs.append(f"{label}: bytes differ")
        elif np.any(np.abs(np.subtract(a["sums"], b["sums"]))
                    > 1e-9 * np.asarray(a.get("scales", np.abs(a["sums"])))):
            # to 1e-9 of the terms' magnitude: another CPU's rounding of a closed loop moved
            # the drive's zero-mean sum from -1.6e-13 to -3.1e-13 N (of terms summing to
            # 2e5 N in magnitude) and its ramp-weighted sum by 9e-9 of itself
            diffs.append(f"{label}: sums {a['sums']} != stored {b['sums']}")
    return diffs


def test_paper_table5_matches_its_stored_fingerprint(tmp_path: Path) -> None:
    now = fingerprint(*run_paper_table5(tmp_path))
    if os.environ.get("MICROVIB_UPDATE_FINGERPRINT"):
        STORED.write_text(json.dumps(now, indent=1) + "\n")
        pytest.skip(f"fingerprint written to {STORED}")
    stored = json.loads(STORED.read_text())
    exact = stored["machine"] == now["machine"]
    assert _differences(now, stored, exact) == [], (
        "paper-table5 no longer gives the recorded results and data "
        f"({'byte-exact' if exact else 'to 1e-9'} comparison)")
