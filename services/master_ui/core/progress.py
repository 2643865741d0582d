"""A one-line text progress bar for `microvib run` (pure: status in, text out)."""

from __future__ import annotations

from dataclasses import dataclass

from microvib.proto.states import Seq

PHASE_NAMES = {
    Seq.IDENTIFYING: "identification",
    Seq.RAMP_UP: "ramp up",
    Seq.RUNNING: "dwell",
    Seq.RAMP_DOWN: "ramp down",
}


@dataclass(frozen=True)
class ProgressView:
    """What one progress line shows. progress is 0..1 within the phase; emulated_s in s."""

    row: int
    n_rows: int
    test: str
    state: str
    phase: str
    progress: float
    emulated_s: float


def phase_label(state: str, phase: str) -> str:
    """The operator's name of what the controller is doing (its phase, else its state)."""
    if phase:
        return phase.replace("_", " ")
    return PHASE_NAMES.get(state, state.lower())


def render(view: ProgressView, width: int = 24) -> str:
    """e.g. `[ 3/18] x-5hz  identification [#########.......]  56%  t=12.30 s`."""
    frac = min(max(view.progress, 0.0), 1.0)
    filled = round(frac * width)
    bar = "#" * filled + "." * (width - filled)
    digits = len(str(view.n_rows))
    return (f"[{view.row:>{digits}}/{view.n_rows}] {view.test}  "
            f"{phase_label(view.state, view.phase):<15} [{bar}] {100 * frac:3.0f}%  "
            f"t={view.emulated_s:.2f} s")
