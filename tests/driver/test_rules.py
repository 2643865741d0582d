"""The kit's pure rules (driver/rules.py): tick accounting, watchdog ramp, force limit."""

from __future__ import annotations

import numpy as np

from microvib.driver.rules import EVENT_FIELDS, TickKeeper, Watchdog, limit

FS = 5000


def test_tick_rules() -> None:
    t = TickKeeper()
    assert t.on_drive(10, 100, tripped=False, realtime=False).action == "resync"
    t.advanced(50, True)
    assert t.on_drive(10, 150, tripped=False, realtime=False).action == "apply"
    t.advanced(50, True)
    assert t.on_drive(10, 150, tripped=False, realtime=False).action == "stale"  # applied
    assert t.on_drive(9, 500, tripped=False, realtime=False).action == "stale"   # old epoch
    assert t.on_drive(10, 260, tripped=False, realtime=False) == ("gap", 60)
    t.advanced(60, False)
    t.advanced(50, False)  # free-ran past 260 while the master paused
    assert t.on_drive(10, 300, tripped=False, realtime=False).action == "rewind"
    assert t.k_next == 300
    # after a trip: fast blocks of the epoch are stale; realtime ones only when over
    assert t.on_drive(10, 400, tripped=True, realtime=False).action == "stale"
    assert t.on_drive(10, 250, tripped=True, realtime=True).action == "stale"
    assert t.on_drive(10, 400, tripped=True, realtime=True).action == "gap"
    assert t.on_drive(11, 0, tripped=True, realtime=False).action == "resync"
    assert t.stale == 4


def test_watchdog_holds_then_ramps_to_zero_within_100_ms() -> None:
    wd = Watchdog(round(0.05 * FS), round(0.045 * FS))
    wd.fresh(np.full((10, 6), 2.0))
    f = np.vstack([wd.free(50) for _ in range(10)])  # 100 ms of free-running
    np.testing.assert_allclose(f[:250], 2.0)  # held for watchdog_s
    assert wd.tripped and np.all(np.diff(f[:, 0]) <= 0)
    assert np.all(f[round(0.095 * FS):] == 0.0)
    wd.fresh(np.ones((5, 6)))
    assert not wd.tripped


def test_limit_clamps_and_flags() -> None:
    f = np.zeros((3, 6))
    f[0, 1], f[1, 4], f[2, 0] = 50.0, np.nan, -np.inf
    out, mask = limit(f, 40.0)
    assert mask == (1 << 1) | (1 << 4) | 1
    assert out[0, 1] == 40.0 and out[1, 4] == 0.0 and out[2, 0] == 0.0


def test_every_event_has_a_severity_and_fields() -> None:
    for kind, (severity, keys) in EVENT_FIELDS.items():
        assert severity in ("info", "warning", "error") and keys, kind


def test_a_new_session_replaces_a_followed_one_only_from_its_start() -> None:
    """Even once the master is gone (or a liveliness loss was reported for it), a block of
    another session takes the plant over only near that session's tick 0 and never with
    session 0 (unknown): a forged k0 10^6 s ahead cannot move the plant's clock."""
    t = TickKeeper()
    assert t.on_drive(1, 0, session=7).action == "resync"
    t.advanced(50, True)
    t.master_gone()
    assert t.on_drive(2**62, 10**6 * FS, session=0).action == "stale"   # the forged block
    assert t.on_drive(2**62, 10**6 * FS, session=99).action == "stale"  # far from its start
    assert t.k_next == 50 and t.session == 7
    assert t.on_drive(1, 50, session=7).action == "apply"  # the live master goes on
    t.advanced(50, True)
    assert t.on_drive(5, 250, session=8).action == "resync"  # a restarted controller
    assert t.session == 8 and t.k_next == 250
