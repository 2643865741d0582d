"""Work the realtime task would otherwise do in one block, done ahead on threads of
their own, below the block processes' priority: fit bases, and commands' preparation.

Fit bases.
A window's joint line fit needs its basis (proto.estimation.fit_basis: the Gram matrix of
its lines over its ticks, ~50 ms for 32 lines over 1 s). Computed by the block that
completes the window, that would overrun a 1 ms task; computed here as soon as the window
is scheduled (numpy releases the GIL for the matrix work), the completing block finds it
in the estimator's cache. A basis not ready in time is computed by the block as before:
correct, only late.

Commands. A Load or Check of a test, an Identify and a Start predict what their motion
will do to the legs before anything moves (a multisine's peaks over the band: 20-90 ms,
which in the task's block stalled it past the plant's 50 ms drive watchdog). Every
command passes through here in arrival order, its prediction made (Plc.prepare), and
reaches the task with it; the task then only decides and acts. An EStop passes ahead of
them: nothing may wait before it (a motion command behind it is refused, latched FAULT).
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from microvib.proto import estimation as est
from microvib.proto import messages as m
from microvib.proto import realtime as rt

Request = tuple[np.ndarray, int, str]  # fitted freqs Hz, window ticks, taper


def _below_block_processes() -> None:
    if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
        # below every block process (a long window's basis takes seconds of CPU), above
        # the host's ordinary work (or the work would not be done in time beside CPU hogs)
        rt.set_fifo(1)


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
        """No more bases: those not begun are dropped (a 3000 s window's takes seconds of
        CPU, which a stopped task's thread spent under whatever ran next), and the thread
        ends after the one it is computing."""
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        self._queue.put(None)

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for the thread to end. A process that forks must (OpenBLAS's fork handler
        waits for a BLAS call of this thread, which waits for the GIL: a deadlock that
        hung `microvib bench`), and one that exits should (a thread forced out of numpy
        at finalization aborts the process)."""
        self._thread.join(timeout_s)

    def _run(self) -> None:
        _below_block_processes()
        while (request := self._queue.get()) is not None:
            freqs_hz, n_ticks, taper = request
            est.fit_basis(freqs_hz, n_ticks, self.fs, taper)
            self.computed += 1


class CommandPreparer:
    """Commands to the task, each with what `prepare` computed for it (module docstring).
    `deliver(cmd, reply, prepared)` hands it on (to the task's inbox)."""

    def __init__(self, prepare: Callable[[Any], Any],
                 deliver: Callable[[Any, Callable[[m.CmdReply], None], Any], None]) -> None:
        self._prepare, self._deliver = prepare, deliver
        self._queue: queue.SimpleQueue[tuple[Any, Callable[[m.CmdReply], None]] | None] = \
            queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name="prepare-commands")
        self._thread.start()

    def put(self, cmd: Any, reply: Callable[[m.CmdReply], None]) -> None:
        if isinstance(cmd, m.EStop):
            self._deliver(cmd, reply, None)
        else:
            self._queue.put((cmd, reply))

    def stop(self) -> None:
        self._queue.put(None)

    def join(self, timeout_s: float | None = None) -> None:
        self._thread.join(timeout_s)

    def _run(self) -> None:
        _below_block_processes()
        while (item := self._queue.get()) is not None:
            cmd, reply = item
            self._deliver(cmd, reply, self._prepare(cmd))
