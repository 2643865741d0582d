"""`microvib run`'s progress on stderr: a tqdm bar per phase on a terminal, one line per
phase otherwise (logs, CI). The text of a line is `core.progress.render`'s."""

from __future__ import annotations

import sys
from typing import Any

from microvib.master_ui.core.progress import ProgressView, phase_label, render
from microvib.proto import messages as m
from microvib.proto.sweepspec import AnySpec


class Progress:
    """The progress bar on stderr: a tqdm bar per phase on a terminal (rate, elapsed,
    redrawn in place), one line per phase otherwise (logs, CI)."""

    def __init__(self, n_rows: int, quiet: bool) -> None:
        self.n_rows, self.quiet = n_rows, quiet
        self.tty = sys.stderr.isatty()
        self.row, self.test, self.k0 = 0, "", 0
        self._last = ("", "")
        self._bar: Any = None

    def begin(self, row: int, spec: AnySpec, k0: int) -> None:
        self.row, self.test, self.k0 = row, spec.name, k0

    def __call__(self, st: m.ControllerStatus) -> None:
        if self.quiet:
            return
        view = ProgressView(self.row, self.n_rows, self.test, st.sequencer_state, st.phase,
                            st.progress, (st.k - self.k0) * m.TICK_S)
        phase = (st.sequencer_state, st.phase)
        if self.tty:
            self._draw(view, phase != self._last)
        elif phase != self._last:
            sys.stderr.write(render(view) + "\n")
            sys.stderr.flush()
        self._last = phase

    def _draw(self, view: ProgressView, new_phase: bool) -> None:
        from tqdm import tqdm  # only on a terminal

        if new_phase or self._bar is None:
            self.end()
            digits = len(str(view.n_rows))
            self._bar = tqdm(total=100, file=sys.stderr, leave=True, unit="%",
                             desc=f"[{view.row:>{digits}}/{view.n_rows}] {view.test} "
                             f"{phase_label(view.state, view.phase):<15}",
                             bar_format="{desc} {bar} {n:3.0f}% {elapsed}{postfix}")
        self._bar.n = round(100 * min(max(view.progress, 0.0), 1.0))
        self._bar.set_postfix_str(f"t={view.emulated_s:.2f} s", refresh=True)

    def end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
