"""The plant's tick accounting after a link recovery: late realtime blocks are stale."""

from __future__ import annotations

from microvib.plant_sim.core.ticks import TickKeeper


def test_a_late_realtime_block_after_a_watchdog_trip_is_stale_not_a_rewind() -> None:
    t = TickKeeper()
    assert t.on_drive(5, 0).action == "resync"
    t.advanced(100, fresh=True)
    t.advanced(1000, fresh=False)  # the link went down: free-run, the watchdog tripped
    # blocks held up on the way arrive: their ticks are over, never applied
    assert t.on_drive(5, 100, late_is_stale=True).action == "stale"
    assert t.on_drive(5, 1095, late_is_stale=True).action == "stale"
    assert t.stale == 2 and t.k_next == 1100
    # the master's live clock (ahead of the plant's free-run): the gap is free-run, applied
    d = t.on_drive(5, 1150, late_is_stale=True)
    assert d.action == "gap" and d.fill_ticks == 50
    # fast pacing (or no trip yet): the master's clock still wins over free-run ticks
    t2 = TickKeeper()
    t2.on_drive(5, 0)
    t2.advanced(100, fresh=True)
    t2.advanced(1000, fresh=False)
    assert t2.on_drive(5, 100).action == "rewind" and t2.k_next == 100
