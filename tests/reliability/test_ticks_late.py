"""The plant's tick accounting after a link recovery: held-up blocks are stale."""

from __future__ import annotations

from microvib.plant_sim.core.ticks import TickKeeper


def _tripped_keeper() -> TickKeeper:
    t = TickKeeper()
    assert t.on_drive(5, 0).action == "resync"
    t.advanced(100, fresh=True)
    t.advanced(1000, fresh=False)  # the link went down: free-run, the watchdog tripped
    return t


def test_a_late_realtime_block_after_a_watchdog_trip_is_stale_not_a_rewind() -> None:
    t = _tripped_keeper()
    # blocks held up on the way arrive: their ticks are over, never applied
    assert t.on_drive(5, 100, tripped=True, realtime=True).action == "stale"
    assert t.on_drive(5, 1095, tripped=True, realtime=True).action == "stale"
    assert t.stale == 2 and t.k_next == 1100
    # the master's live clock (ahead of the plant's free-run): the gap is free-run, applied
    d = t.on_drive(5, 1150, tripped=True, realtime=True)
    assert d.action == "gap" and d.fill_ticks == 50


def test_after_a_trip_a_fast_block_of_the_old_epoch_is_stale_a_new_epoch_resyncs() -> None:
    t = _tripped_keeper()
    # a fast controller's blocks held up in the link (its abort ramp, say): whatever their
    # ticks, the session they belong to ended with the trip
    assert t.on_drive(5, 100, tripped=True).action == "stale"
    assert t.on_drive(5, 1500, tripped=True).action == "stale"
    assert t.stale == 2 and t.k_next == 1100
    # the controller resumes with a new epoch: its clock is taken
    assert t.on_drive(6, 400, tripped=True).action == "resync" and t.k_next == 400


def test_a_lower_epoch_is_an_old_session_replayed_never_a_restart() -> None:
    t = TickKeeper()
    assert t.on_drive(7, 0).action == "resync"
    t.advanced(100, fresh=True)
    assert t.on_drive(9, 5000).action == "resync" and t.k_next == 5000
    t.advanced(100, fresh=True)
    assert t.on_drive(7, 100).action == "stale" and t.on_drive(8, 5100).action == "stale"
    assert t.epoch == 9 and t.k_next == 5100 and t.stale == 2


def test_without_a_trip_the_fast_master_clock_wins_over_free_run_ticks() -> None:
    t = _tripped_keeper()
    assert t.on_drive(5, 100).action == "rewind" and t.k_next == 100
