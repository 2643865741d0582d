"""Sample arrays on the wire: raw little-endian float64 bytes, row-major, the shape given by
the message's integer fields. Only the messages' own constructors and accessors
(proto/messages.py) call these; everyone else goes through them.
"""

from __future__ import annotations

import numpy as np

F64 = np.dtype("<f8")


class ProtoError(ValueError):
    """A payload that is not a valid message: garbage, wrong version, wrong array size."""


def pack(a: np.ndarray, shape: tuple[int, ...] | None = None, what: str = "array") -> bytes:
    """`a` as little-endian float64 bytes; with `shape`, `a` must have that shape."""
    x = np.ascontiguousarray(a, dtype=F64)
    if shape is not None and x.shape != shape:
        raise ValueError(f"{what}: shape {x.shape}, expected {shape}")
    return x.tobytes()


def view(data: bytes, shape: tuple[int, ...], what: str = "array") -> np.ndarray:
    """Raw float64 bytes as a read-only array of `shape` (no copy).

    Raises ProtoError when the byte count does not match the shape.
    """
    expected = 8 * int(np.prod(shape))
    if len(data) != expected:
        raise ProtoError(f"{what}: {len(data)} bytes, expected {expected} for shape {shape}")
    return np.frombuffer(data, dtype=F64).reshape(shape)
