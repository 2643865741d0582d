"""The FRF the drive is computed from: container, interpolation (with a note saying how
each requested line was obtained), wire conversion.

H[f, i, j] = output DOF i at O (m/s^2 or rad/s^2) per N on leg j (eq. 13, errata 8).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from microvib.proto.messages import FrfMsg


@dataclass(frozen=True)
class FillNote:
    """How H at one requested frequency was obtained (see Frf.fill_notes).

    method: "measured" (an identified line), "interpolated" (between f0_hz and f1_hz) or
    "outside" (beyond the FRF's range). modes_between_hz: modes strictly between the
    neighbours; h_ratio: larger / smaller spectral norm of H at the neighbours; flagged:
    the fill is not to be trusted (a mode or a jump of |H| between the neighbours).
    """

    freq_hz: float
    method: str
    f0_hz: float | None = None
    f1_hz: float | None = None
    modes_between_hz: list[float] = field(default_factory=list)
    h_ratio: float = 1.0
    flagged: bool = False

    @property
    def note(self) -> str:
        """One line of text: "measured", "interpolated between 5 and 6 Hz (mode at ...)"."""
        if self.method != "interpolated":
            return "measured" if self.method == "measured" else "outside the identified range"
        text = f"interpolated between {self.f0_hz:g} and {self.f1_hz:g} Hz"
        why = [f"mode at {m:.4g} Hz between" for m in self.modes_between_hz]
        if self.h_ratio > 1.0 and self.flagged and not why:
            why.append(f"|H| changes x{self.h_ratio:.3g} between")
        return text + (f" (WARNING: {'; '.join(why)})" if self.flagged else "")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: freq_hz, method, note, f0_hz, f1_hz, modes_between_hz, h_ratio,
        flagged."""
        return {"freq_hz": self.freq_hz, "method": self.method, "note": self.note,
                "f0_hz": self.f0_hz, "f1_hz": self.f1_hz,
                "modes_between_hz": list(self.modes_between_hz), "h_ratio": self.h_ratio,
                "flagged": self.flagged}


@dataclass(frozen=True)
class Frf:
    """freqs_hz (n,) ascending; h (n, 6, 6) complex; cond (n,); coherence (n, 6, 6) or
    None; method ("stepped", "multisine", "model", ...); emulated_s it took to measure."""

    freqs_hz: np.ndarray
    h: np.ndarray
    method: str
    emulated_s: float = 0.0
    coherence: np.ndarray | None = None
    cond: np.ndarray = field(default_factory=lambda: np.zeros(0))
    info: dict[str, Any] = field(default_factory=dict)
    plant_id: str = ""  # the plant it was identified on (FrfMsg.plant_id)

    def __post_init__(self) -> None:
        order = np.argsort(self.freqs_hz)
        object.__setattr__(self, "freqs_hz", np.asarray(self.freqs_hz, float)[order])
        object.__setattr__(self, "h", np.asarray(self.h, complex)[order])
        if self.coherence is not None:
            object.__setattr__(self, "coherence", np.asarray(self.coherence)[order])
        object.__setattr__(self, "cond", np.linalg.cond(self.h))

    def scaled_inverse(self, cond_max: float) -> tuple[np.ndarray, np.ndarray]:
        """sweep_math.scaled_inverse of this FRF, computed once per cond_max (the PLC asks
        for it when the FRF is set, so that a sweep's Start in the realtime task only
        interpolates: the SVDs took 50-120 ms there, most of the 100 ms watchdog)."""
        from microvib.controller.core.sweep_math import scaled_inverse

        cache: dict[float, tuple[np.ndarray, np.ndarray]] = self.__dict__.setdefault(
            "_scaled_inverse", {})
        if cond_max not in cache:
            cache[cond_max] = scaled_inverse(self.freqs_hz, self.h, cond_max)
        return cache[cond_max]

    def covers(self, freqs_hz: np.ndarray) -> list[int]:
        """Indices of the freqs this FRF cannot give (outside its range)."""
        lo, hi = self.freqs_hz[0] - 1e-9, self.freqs_hz[-1] + 1e-9
        return [i for i, f in enumerate(freqs_hz) if not lo <= f <= hi]

    def at(self, freqs_hz: np.ndarray) -> np.ndarray:
        """H at freqs_hz (m,), (m, 6, 6) complex: exact where measured, else linear
        interpolation of the real and imaginary parts between the neighbouring lines.
        Raises ValueError outside the measured range."""
        freqs_hz = np.asarray(freqs_hz, dtype=float)
        bad = self.covers(freqs_hz)
        if bad:
            raise ValueError(f"{freqs_hz[bad[0]]} Hz outside the FRF's range "
                             f"[{self.freqs_hz[0]}, {self.freqs_hz[-1]}] Hz")
        out = np.empty((len(freqs_hz), 6, 6), complex)
        for n, f in enumerate(freqs_hz):
            i = int(np.searchsorted(self.freqs_hz, f))
            if i < len(self.freqs_hz) and abs(self.freqs_hz[i] - f) < 1e-9:
                out[n] = self.h[i]
            elif i > 0 and abs(self.freqs_hz[i - 1] - f) < 1e-9:
                out[n] = self.h[i - 1]
            else:
                f0, f1 = self.freqs_hz[i - 1], self.freqs_hz[i]
                w = (f - f0) / (f1 - f0)
                out[n] = (1 - w) * self.h[i - 1] + w * self.h[i]
        return out

    def fill_notes(self, freqs_hz: np.ndarray, modes_hz: np.ndarray | None = None,
                   jump_ratio: float = 1.5) -> list[FillNote]:
        """How `at` obtains H at each of freqs_hz (m,): one FillNote per frequency.

        "measured" when the frequency is one of this FRF's lines (as `at` matches), else
        "interpolated between f0 and f1 Hz" (linear in re/im, see `at`), flagged when a
        mode (modes_hz, Hz) lies strictly between f0 and f1 or when the spectral norm of H
        changes by more than jump_ratio between them: linear interpolation across a
        resonance is wrong by tens of %. "outside" beyond the measured range."""
        modes = np.asarray([] if modes_hz is None else modes_hz, dtype=float)
        notes = []
        for f in np.asarray(freqs_hz, dtype=float):
            i = int(np.searchsorted(self.freqs_hz, f))
            near = [j for j in (i - 1, i) if 0 <= j < len(self.freqs_hz)
                    and abs(self.freqs_hz[j] - f) < 1e-9]
            if near:
                notes.append(FillNote(float(f), "measured"))
            elif i == 0 or i == len(self.freqs_hz):
                notes.append(FillNote(float(f), "outside", flagged=True))
            else:
                f0, f1 = float(self.freqs_hz[i - 1]), float(self.freqs_hz[i])
                n0 = float(np.linalg.norm(self.h[i - 1], 2))
                n1 = float(np.linalg.norm(self.h[i], 2))
                ratio = float(max(n0, n1) / max(min(n0, n1), 1e-300))
                # a degenerate pair (x/y, rx/ry) is one mode to the reader
                between = sorted({round(float(x), 6) for x in modes if f0 < x < f1})
                notes.append(FillNote(float(f), "interpolated", f0, f1, between, ratio,
                                      bool(between) or ratio > jump_ratio))
        return notes

    def to_msg(self, run_uid: str) -> FrfMsg:
        return FrfMsg.of(run_uid=run_uid, method=self.method, freqs_hz=self.freqs_hz,
                         h=self.h, cond=self.cond, coherence=self.coherence,
                         emulated_s=float(self.emulated_s), plant_id=self.plant_id)


def frf_from_msg(msg: FrfMsg) -> Frf:
    """An Frf from the wire; ValueError naming the field if the arrays do not fit."""
    n = len(msg.freqs_hz)
    if n == 0:
        raise ValueError("frf.freqs_hz: empty")
    f = np.asarray(msg.freqs_hz, float)
    if not np.all(np.isfinite(f)) or np.any(f <= 0) or len(np.unique(f)) != n:
        raise ValueError("frf.freqs_hz: must be finite, positive and distinct")
    for name, data in (("h_re", msg.h_re), ("h_im", msg.h_im)):
        if len(data) != n * 36 * 8:
            raise ValueError(f"frf.{name}: {len(data)} bytes, expected {n * 36 * 8}")
    h = msg.h_array()
    if not np.all(np.isfinite(h)):
        raise ValueError("frf.h_re/h_im: not finite")
    coh_view = msg.coherence_array() if len(msg.coherence) == n * 36 * 8 else None
    coh = None if coh_view is None else coh_view.copy()
    return Frf(freqs_hz=f, h=h, method=msg.method or "loaded", emulated_s=msg.emulated_s,
               coherence=coh, plant_id=msg.plant_id)
