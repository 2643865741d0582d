"""The controller's peer presence: a check's late answer never overrides newer news."""

from microvib.controller.shell.presence import PeerPresence


def test_a_check_finds_lost_only_what_was_present_and_unheard_of_since() -> None:
    p = PeerPresence()
    p.heard("plant", True)
    p.heard("daq", True)
    asked = p.ask()
    assert p.answer(asked, {"plant"}) == ["daq"]
    assert p.answer(p.ask(), {"plant"}) == []  # lost already: said once


def test_a_successor_announced_while_the_check_ran_is_not_lost() -> None:
    """The DAQ killed: its token's loss mislabelled, a check asked; its successor
    announces itself before the check's answer (which does not list it yet)."""
    p = PeerPresence()
    p.heard("plant", True)
    p.heard("daq", True)
    asked = p.ask()
    p.heard("daq", False)
    p.heard("daq", True)
    assert p.answer(asked, {"plant"}) == []
    assert p.answer(p.ask(), {"plant", "daq"}) == []
