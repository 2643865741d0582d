"""Fit bases computed ahead, on a thread of their own.

A window's joint line fit needs its basis (proto.estimation.fit_basis: the Gram matrix of
its lines over its ticks, ~50 ms for 32 lines over 1 s). Computed by the block that
completes the window, that would overrun a 1 ms task; computed here as soon as the window
is scheduled (numpy releases the GIL for the matrix work), the completing block finds it
in the estimator's cache. A basis not ready in time is computed by the block as before:
correct, only late.
"""

from __future__ import annotations

import os
import queue
import threading

import numpy as np

from microvib.proto import estimation as est
from microvib.proto import messages as m
from microvib.proto import realtime as rt

Request = tuple[np.ndarray, int, str]  # fitted freqs Hz, window ticks, taper


class BasisPrefetcher:
    def __init__(self, fs: int = m.TICK_RATE_HZ) -> None:
        self.fs = fs
        self.computed = 0
        self._queue: queue.SimpleQueue[Request | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, daemon=True, name="fit-bases")
        self._thread.start()

    def put(self, requests: list[Request]) -> None:
        for request in requests:
            self._queue.put(request)

    def stop(self) -> None:
        self._queue.put(None)

    def _run(self) -> None:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            # below every block process (a long window's basis takes seconds of CPU), above
            # the host's ordinary work (or the basis would not be ready beside CPU hogs)
            rt.set_fifo(1)
        while (request := self._queue.get()) is not None:
            freqs_hz, n_ticks, taper = request
            est.fit_basis(freqs_hz, n_ticks, self.fs, taper)
            self.computed += 1
