"""Plant sessions (controller/core/sessions.py): a status from a new session re-reads the
plant's description once; the old plant's statuses never trigger one back."""

from __future__ import annotations

from microvib.controller.core.sessions import PlantSessions


def test_a_new_session_beside_the_described_one_is_read_once() -> None:
    s = PlantSessions()
    assert not s.on_status("a")  # start-up: the first fetch decides
    s.described("a")
    assert not s.on_status("a") and not s.on_status("")
    assert s.on_status("b")          # the successor, while "a" is still up
    assert not s.on_status("c")      # one re-read at a time
    s.described("b")
    s.reread_done("b", ok=True)
    assert not s.on_status("a") and not s.on_status("b")  # the old one's late statuses
    assert s.current == "b"
    assert s.on_status("c")


def test_a_failed_reread_is_retried_by_a_later_status() -> None:
    s = PlantSessions()
    s.described("a")
    assert s.on_status("b")
    s.reread_done("b", ok=False)
    assert s.current == "a" and s.on_status("b")
