"""Which plant the controller is configured from, by session (pure: no zenoh, no clock).

A plant's liveliness token has one key for every plant (`alive/plant`), so while a swapped
plant and its successor are both up the router reports no new token. Each plant stamps its
`PlantStatus` with its session id (its zenoh zid): a status from a session never seen,
while another plant is described, is a new plant whose description must be read (from that
session's reply). Rules:
- before the first description (start-up) statuses decide nothing: the first fetch does;
- one re-read at a time; a session is seen once (the old plant's statuses that keep coming
  until it leaves never trigger a re-read back to it);
- a re-read that found no reply forgets the session, so a later status of it retries.
"""

from __future__ import annotations


class PlantSessions:
    """The rules of the module docstring; the shell calls it under one lock."""

    def __init__(self) -> None:
        self.current = ""  # the session the task was last described from ("" unknown)
        self.seen: set[str] = set()
        self.rereading = False

    def on_status(self, session: str) -> bool:
        """A plant/status from `session`: True when its description must be read now."""
        if not session or session in self.seen or not self.current or self.rereading:
            return False
        self.seen.add(session)
        self.rereading = True
        return True

    def described(self, session: str) -> None:
        """The task got a description from `session` ("" if the reply did not say)."""
        self.current = session or self.current
        if session:
            self.seen.add(session)

    def reread_done(self, session: str, ok: bool) -> None:
        """The re-read for `session` ended (ok: it described itself)."""
        self.rereading = False
        if not ok:
            self.seen.discard(session)
