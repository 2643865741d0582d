"""Waiting, bounded, for a condition that other processes make true (benchmarks, tests)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def wait_for(predicate: Callable[[], Any], timeout_s: float, what: str,
             poll_s: float = 0.02) -> Any:
    """Poll `predicate` (bounded by timeout_s of wall clock) until it returns a truthy value,
    and return that value; TimeoutError naming `what` otherwise."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
