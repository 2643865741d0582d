"""Report figures (matplotlib, Agg, no pyplot): each returns a PNG as base64 text.

Time domain and spectrum in the layout of the paper's Figures 9-11 (ATx, ATy, ATz in mg;
ARx, ARy, ARz in mrad/s^2), and the FRF (|H| and phase per element, condition number).
"""

from __future__ import annotations

import base64
import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from microvib.master_ui.core.units import LABELS, UNITS

DPI = 80
LEG_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def _png(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _six_axes(title: str) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(10, 6.5))
    axes = fig.subplots(3, 2, sharex=True).T.reshape(-1)  # column 1 translations, 2 rotations
    fig.suptitle(title, fontsize=11)
    return fig, axes


def time_figure(t_s: np.ndarray, y_op: np.ndarray, title: str) -> str:
    """Six time curves: t_s (n,) s, y_op (n, 6) in mg / mrad/s^2."""
    fig, axes = _six_axes(title)
    for i, ax in enumerate(axes):
        ax.plot(t_s, y_op[:, i], lw=0.9, color="#1f4e79")
        ax.set_ylabel(f"{LABELS[i]} ({UNITS[i]})", fontsize=8)
        ax.grid(True, lw=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes[[2, 5]]:
        ax.set_xlabel("time (s)", fontsize=8)
    return _png(fig)


def spectrum_figure(f_hz: np.ndarray, amp_op: np.ndarray, title: str,
                    targets: list[tuple[float, np.ndarray]] | None = None,
                    f_max_hz: float | None = None) -> str:
    """Six amplitude spectra: f_hz (m,), amp_op (m, 6) peak in mg / mrad/s^2; targets as
    (freq_hz, per-axis target (6,)) markers."""
    fig, axes = _six_axes(title)
    keep = f_hz <= (f_max_hz or f_hz[-1])
    for i, ax in enumerate(axes):
        ax.plot(f_hz[keep], amp_op[keep, i], lw=0.8, color="#1f4e79")
        for f, tgt in targets or []:
            if tgt[i] > 0:
                ax.plot([f], [tgt[i]], "x", color="#c00000", ms=6)
        ax.set_ylabel(f"{LABELS[i]} ({UNITS[i]})", fontsize=8)
        ax.grid(True, lw=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes[[2, 5]]:
        ax.set_xlabel("frequency (Hz)", fontsize=8)
    return _png(fig)


def frf_figure(freqs_hz: np.ndarray, h: np.ndarray, cond: np.ndarray | None, title: str
               ) -> str:
    """|H[i, j]| per output DOF i (one panel each, a curve per leg j) and cond(H)."""
    fig = Figure(figsize=(10, 8))
    grid = fig.subplots(4, 2).reshape(-1)
    fig.suptitle(title, fontsize=11)
    marker = "o-" if len(freqs_hz) < 12 else "-"
    si_units = ("(m/s^2)/N",) * 3 + ("(rad/s^2)/N",) * 3
    for i in range(6):
        ax = grid[i]
        mag = np.abs(h[:, i, :])
        positive = mag[mag > 0]
        log = positive.size > 0 and positive.max() / positive.min() > 10
        for j in range(6):
            (ax.semilogy if log else ax.plot)(freqs_hz, mag[:, j] if not log else
                                              mag[:, j] + 1e-300, marker, ms=3, lw=0.8,
                                              color=LEG_COLOURS[j], label=f"leg {j + 1}")
        ax.set_ylabel(f"|H| {LABELS[i]}\n{si_units[i]}", fontsize=7)
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.grid(True, which="both", lw=0.3)
        ax.tick_params(labelsize=7)
    handles, labels = grid[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=6, fontsize=7,
               bbox_to_anchor=(0.5, 0.955))
    ax = grid[6]
    for j in range(6):
        ax.plot(freqs_hz, np.degrees(np.unwrap(np.angle(h[:, 0, j]))), marker, ms=3,
                lw=0.8, color=LEG_COLOURS[j])
    ax.set_ylabel("phase H[x, j], unwrapped (deg)", fontsize=7)
    ax.set_xlabel("frequency (Hz)", fontsize=8)
    ax.grid(True, lw=0.3)
    ax.tick_params(labelsize=7)
    ax = grid[7]
    if cond is not None and len(cond):
        log = cond.min() > 0 and cond.max() / cond.min() > 10
        (ax.semilogy if log else ax.plot)(freqs_hz, cond, marker, ms=3, lw=0.9,
                                          color="#444444")
    ax.set_ylabel("cond(H)", fontsize=8)
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("frequency (Hz)", fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    ax.tick_params(labelsize=7)
    return _png(fig)


def ident_figure(freqs_hz: np.ndarray, h: np.ndarray, cond: np.ndarray | None,
                 coherence: np.ndarray | None, title: str) -> str:
    """An identification's FRF: |H| of the diagonal-dominant path per DOF (DOF i, every
    leg), the unwrapped phase of each DOF's strongest leg, the coherence (when the method
    estimates one) and cond(H), against frequency. h, coherence: (F, 6, 6)."""
    fig = Figure(figsize=(10, 8))
    ax_mag, ax_ph, ax_coh, ax_cond = fig.subplots(4, 1, sharex=True)
    fig.suptitle(title, fontsize=11)
    marker = "o-" if len(freqs_hz) < 12 else "-"
    for i in range(6):
        j = int(np.argmax(np.abs(h[:, i, :]).max(axis=0)))  # the leg that drives DOF i most
        colour = LEG_COLOURS[i]
        ax_mag.semilogy(freqs_hz, np.abs(h[:, i, j]) + 1e-300, marker, ms=3, lw=0.8,
                        color=colour, label=f"{LABELS[i]} / leg {j + 1}")
        ax_ph.plot(freqs_hz, np.degrees(np.unwrap(np.angle(h[:, i, j]))), marker, ms=3,
                   lw=0.8, color=colour)
        if coherence is not None:
            ax_coh.plot(freqs_hz, coherence[:, i, j], marker, ms=3, lw=0.8, color=colour)
    ax_mag.set_ylabel("|H| (SI/N)", fontsize=8)
    ax_mag.legend(fontsize=7, ncol=3)
    ax_ph.set_ylabel("phase, unwrapped (deg)", fontsize=8)
    ax_coh.set_ylabel("coherence", fontsize=8)
    if coherence is None:
        ax_coh.text(0.5, 0.5, "no coherence: this method gives none", ha="center",
                    va="center", transform=ax_coh.transAxes, fontsize=8)
    if cond is not None and len(cond):
        ax_cond.semilogy(freqs_hz, cond, marker, ms=3, lw=0.9, color="#444444")
    ax_cond.set_ylabel("cond(H)", fontsize=8)
    ax_cond.set_xlabel("frequency (Hz)", fontsize=8)
    for ax in (ax_mag, ax_ph, ax_coh, ax_cond):
        ax.grid(True, which="both", lw=0.3)
        ax.tick_params(labelsize=7)
        ax.yaxis.set_minor_formatter(NullFormatter())
    return _png(fig)
