"""Keep numba's on-disk cache honest across modules.

numba's `cache=True` keys a compiled function on its own source file only: a kernel in
kernels.py that inlines functions from dynamics.py or sensors.py would silently keep stale
machine code after an edit of those files. On import, this hashes the kernel sources and,
when they changed since the cache was written, deletes the cached kernels of these modules
(numba then recompiles them once). Touches only this package's __pycache__.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_HERE = Path(__file__).resolve().parent
MODULES = ("actuator", "dynamics", "kernels", "sensors")


def check() -> None:
    """Drop this package's numba cache files when any kernel source changed."""
    digest = hashlib.sha1()
    for name in MODULES:
        digest.update((_HERE / f"{name}.py").read_bytes())
    cache = _HERE / "__pycache__"
    stamp = cache / "plant_kernels.sha1"
    try:
        if stamp.read_text() == digest.hexdigest():
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for name in MODULES:
            for f in cache.glob(f"{name}.*.nb[ic]"):
                f.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:  # a read-only install: numba falls back to compiling in memory
        pass
