"""Keep numba's on-disk cache of the plant's kernels honest across modules.

numba's `cache=True` keys a compiled function on its own source file only: a kernel in
core/kernels.py that inlines functions from dynamics.py or sensors.py would silently keep
stale machine code after an edit of those files. `check()` hashes the kernel sources and,
when they changed since the cache was written, deletes the cached kernels of these modules
(numba then recompiles them once). Touches only core's __pycache__. The plant's entry
point calls it before the kernels load (the core itself never touches files); so does the
test session.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_CORE = Path(__file__).resolve().parent.parent / "core"
MODULES = ("actuator", "dynamics", "kernels", "sensors")


def check() -> None:
    """Drop the core's numba cache files when any kernel source changed."""
    digest = hashlib.sha1()
    for name in MODULES:
        digest.update((_CORE / f"{name}.py").read_bytes())
    cache = _CORE / "__pycache__"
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
