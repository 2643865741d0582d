"""Which run file a reference names: a run uid, a unique prefix of one, or a file name.

One rule for every reader of run files (`microvib report`, `microvib export`, the UI's
report links): an exact uid wins over a prefix; an ambiguous reference is refused with
every candidate listed (uid, test, file), newest first, so the operator can pick one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

MAX_LISTED = 20


@dataclass(frozen=True)
class Candidate:
    """A run file: its uid, test name, start (sortable text or number) and path."""

    run_uid: str
    test: str
    start: object
    path: str


class RunRefError(LookupError):
    """No run or several runs match; the message lists the candidates."""


def pick(ref: str, candidates: Sequence[Candidate], directory: str | Path) -> Path:
    """The one run file `ref` names among `candidates` (the run files of `directory`)."""
    exact = [c for c in candidates if c.run_uid == ref]
    hits = exact or [c for c in candidates if c.run_uid.startswith(ref)]
    if len(hits) == 1:
        return Path(hits[0].path)
    if not hits:
        raise RunRefError(f"{ref}: no run file with that path, file name or run uid (prefix) "
                          f"in {directory} ({len(candidates)} run file(s) there)")
    hits = sorted(hits, key=lambda c: str(c.run_uid), reverse=True)
    lines = [f"  {c.run_uid}  {c.test}  {Path(c.path).name}" for c in hits[:MAX_LISTED]]
    more = [f"  ... and {len(hits) - MAX_LISTED} more"] if len(hits) > MAX_LISTED else []
    why = "the same uid" if exact else "that prefix"
    raise RunRefError("\n".join([f"{ref}: {len(hits)} runs with {why} in {directory}; "
                                 "name one by a longer uid prefix or its file:",
                                 *lines, *more]))
