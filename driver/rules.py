"""The plant side of the contract as pure rules (no I/O, no clock): tick accounting, the
drive watchdog and its ramp, force limiting, and the table of plant events.

These are the rules of proto/README.md ("What a plant must do") and DRIVER_GUIDE.md; the
kit (`microvib.driver.kit`) applies them around a device's `step()`, and the conformance
suite (tests/conformance/) checks them over the wire. Tick accounting, block by block:

- the first block, or a higher `epoch` (a restarted controller, or one that brings its I/O
  up again): the plant's tick becomes the block's k0 ("resync"), then apply;
- a lower epoch, or k0 below the end of the last applied block: stale (dropped, counted,
  reported); a stale force is never applied;
- k0 at or after that end but below the plant's next tick: the plant free-ran past k0 while
  the master paused; the master's clock wins ("rewind": the label moves back), then apply;
- after the watchdog tripped, a block of the same epoch was held up on the way: a realtime
  one whose first tick is below the plant's next tick, and any fast or step one, is stale;
- k0 above the next tick ("gap"): the missing ticks happened; they are stepped on the held
  (watchdog-ramped) command and published as free-running blocks, then the block applies;
  a gap over `max_gap_ticks` is jumped ("jump": the label moves, nothing is stepped).

Session identity: ticks and epochs are compared within one controller `session` only (the
random id in every drive block). A block of a session the plant has not followed yet starts
over as a resync whatever its epoch (a restarted controller whose wall clock is behind its
predecessor's is followed at once), but only once the master of the current session is gone
(`master_gone()`: its liveliness token went away); while it is present, another session's
block is stale (a forged or stray block cannot take the plant over). A block of a session
the plant has left behind is stale. A new session replaces a followed one only from a
block near its start (k0 <= proto's NEW_SESSION_MAX_K0, 10 min: a controller counts its ticks from
0) and never for session 0 (unknown): the chaos suite's forged block, session 0 and k0 10^6 s
ahead, arriving after a spurious loss of the master's token, had moved the plant's tick
10^6 s on, and every block of the live controller was stale from then on.

The latched safe state (`SafeLatch`): once the watchdog has tripped, no block of any epoch
or session drives the legs until one of a newer motion comes (the controller counts the
motions it begins: identify, start, jog; it begins one only after an operator's Reset of
the fault the trip caused). Until then blocks are answered at zero force and their sensor
blocks say `watchdog_tripped`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np

from microvib.proto.messages import may_start_session

if TYPE_CHECKING:
    from microvib.proto.messages import Severity

Action = Literal["apply", "stale", "resync", "rewind", "gap", "jump"]

# Every plant event: kind -> (severity, the keys its `data` always has). Documented in
# DRIVER_GUIDE.md; the conformance suite checks events against it.
EVENT_FIELDS: dict[str, tuple[Severity, tuple[str, ...]]] = {
    "watchdog_tripped": ("error", ("k0",)),
    "watchdog_cleared": ("info", ("k0",)),
    "saturation": ("warning", ("k0", "legs")),
    "endstop": ("error", ("k0", "legs")),
    "stale_dropped": ("warning", ("k0", "count")),
    "resync": ("info", ("k0", "epoch")),
    "rewind": ("info", ("k0", "epoch")),
    "jump": ("info", ("k0", "epoch")),
    "gap": ("warning", ("k0", "ticks")),
    "garbage": ("warning", ("count",)),
    "refused": ("error", ("k0",)),
    "pacing_refused": ("error", ("k0", "pacing")),
    "safe_latched": ("error", ("k0", "session", "motion")),
    "safe_released": ("info", ("k0", "session", "motion")),
}
RETIRED_SESSIONS = 64  # sessions left behind that are remembered as stale


class Decision(NamedTuple):
    """What to do with one drive block; `fill_ticks` ticks to step first (a gap)."""

    action: Action
    fill_ticks: int = 0


class TickKeeper:
    """The plant's view of the controller's clock (module docstring)."""

    def __init__(self, max_gap_ticks: int = 50_000) -> None:
        self.max_gap_ticks = max_gap_ticks
        self.session: int | None = None
        self.retired: list[int] = []  # sessions followed before (newest last)
        self.open_to_new = True  # no session yet, or its master gone: a new one may come
        self.epoch: int | None = None
        self.k_next = 0   # the plant's next tick label
        self.k_drive = 0  # the tick after the last applied drive block
        self.stale = self.resyncs = self.gaps = 0

    def on_drive(self, epoch: int, k0: int, *, tripped: bool = False,
                 realtime: bool = False, session: int = 0) -> Decision:
        """Classify a drive block; on resync or jump `k_next` already moved to k0.

        tripped: the watchdog tripped since the last applied block; realtime: the block is
        paced in real time; session: the controller's session id (module docstring)."""
        if session != self.session:
            implausible = self.session is not None and not may_start_session(session, k0)
            if session in self.retired or not self.open_to_new or implausible:
                self.stale += 1
                return Decision("stale")
            if self.session is not None:
                self.retired = [*self.retired, self.session][-RETIRED_SESSIONS:]
            self.session, self.epoch, self.open_to_new = session, None, False
        if self.epoch is not None and epoch < self.epoch:
            self.stale += 1
            return Decision("stale")
        if self.epoch is None or epoch > self.epoch:
            self.epoch, self.k_next, self.k_drive = epoch, k0, k0
            self.resyncs += 1
            return Decision("resync")
        if k0 < self.k_drive or (tripped and (not realtime or k0 < self.k_next)):
            self.stale += 1
            return Decision("stale")
        if k0 < self.k_next:
            self.k_next = k0
            self.resyncs += 1
            return Decision("rewind")
        if k0 > self.k_next:
            self.gaps += 1
            if k0 - self.k_next > self.max_gap_ticks:
                self.k_next = k0
                return Decision("jump")
            return Decision("gap", k0 - self.k_next)
        return Decision("apply")

    def master_gone(self) -> None:
        """The controller's liveliness token went away: a new session may be followed."""
        self.open_to_new = True

    def advanced(self, n_ticks: int, fresh: bool) -> None:
        """n_ticks were stepped from k_next on: a drive block (fresh) or free-running."""
        self.k_next += n_ticks
        if fresh:
            self.k_drive = self.k_next


class SafeLatch:
    """The latched safe state after a watchdog trip (module docstring).

    `trip()` when the watchdog trips; `admit(session, motion)` for every block the tick
    rules accept: True to apply its forces, False to apply zero force instead. Released
    by a block of a motion the plant has not seen before the trip: a higher `motion` of
    the same session, or any motion (> 0) of a new session (a restarted controller begins
    motions only on an operator's command)."""

    def __init__(self) -> None:
        self.latched = False
        self.last: tuple[int, int] = (0, 0)   # (session, motion) of the last applied block
        self.held: tuple[int, int] = (0, 0)   # ... when the latch closed

    def trip(self) -> bool:
        """The watchdog tripped: latch (True if it was open)."""
        if self.latched:
            return False
        self.latched, self.held = True, self.last
        return True

    def admit(self, session: int, motion: int) -> bool:
        if self.latched:
            h_session, h_motion = self.held
            newer = motion > h_motion if session == h_session else motion > 0
            if not newer:
                return False
            self.latched = False
        self.last = (session, motion)
        return True


class Watchdog:
    """Counts ticks without a fresh command; after `hold_ticks` of them it trips and the
    held command ramps linearly to zero over `ramp_ticks` (hold + ramp <= 100 ms)."""

    def __init__(self, hold_ticks: int, ramp_ticks: int) -> None:
        self.hold_ticks, self.ramp_ticks = hold_ticks, max(1, ramp_ticks)
        self.idle = 0
        self.held = np.zeros(6)

    @property
    def tripped(self) -> bool:
        return self.idle >= self.hold_ticks

    def fresh(self, force_n: np.ndarray) -> None:
        """A fresh block (n, 6) N was applied: its last tick's command is held."""
        self.idle = 0
        self.held = force_n[-1].copy()

    def free(self, n_ticks: int) -> np.ndarray:
        """The commands (n_ticks, 6) N of n_ticks without a fresh block: held, then ramped."""
        t = self.idle + np.arange(1, n_ticks + 1)
        scale = np.clip(1.0 - (t - self.hold_ticks) / self.ramp_ticks, 0.0, 1.0)
        self.idle += n_ticks
        return scale[:, None] * self.held


def limit(force_n: np.ndarray, peak_n: float) -> tuple[np.ndarray, int]:
    """(commands clamped to +/- peak_n with non-finite ones as 0 N, the legs mask of both)."""
    if np.abs(force_n).max() <= peak_n:  # the usual block (NaN compares False): one pass
        return force_n.copy(), 0
    bad = ~np.isfinite(force_n) | (np.abs(np.nan_to_num(force_n)) > peak_n)
    mask = int(np.bitwise_or.reduce(bad.any(0) << np.arange(6)))
    return np.clip(np.nan_to_num(force_n, nan=0.0, posinf=0.0, neginf=0.0), -peak_n, peak_n), mask
