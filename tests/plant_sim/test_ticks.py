"""Tick accounting of drive blocks."""

from microvib.plant_sim.core.ticks import TickKeeper


def test_contiguous_stale_rewind_gap_jump_and_resync() -> None:
    t = TickKeeper(max_gap_ticks=1000)
    assert t.on_drive(3, 500).action == "resync" and t.k_next == 500
    t.advanced(100, fresh=True)
    assert t.on_drive(3, 600).action == "apply"
    t.advanced(100, fresh=True)
    assert t.on_drive(3, 600).action == "stale" and t.stale == 1  # a duplicate
    t.advanced(50, fresh=False)  # free-run past 700 while the master paused
    d = t.on_drive(3, 700)
    assert d.action == "rewind" and t.k_next == 700
    t.advanced(100, fresh=True)
    d = t.on_drive(3, 900)
    assert d.action == "gap" and d.fill_ticks == 100
    t.advanced(100, fresh=False)
    assert t.on_drive(3, 900).action == "apply"
    t.advanced(100, fresh=True)
    assert t.on_drive(3, 1_000_000).action == "jump" and t.k_next == 1_000_000
    assert t.on_drive(4, 0).action == "resync" and t.k_next == 0  # restarted controller
