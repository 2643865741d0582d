"""The DAQ's health events (core.events.HealthEvents), without a transport: each change is
said once, in tick order, and the measurement's validity is tracked across blocks."""

from __future__ import annotations

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.events import HealthEvents
from microvib.daq.core.health import HealthChange
from microvib.daq.core.pipeline import BlockReport
from microvib.daq.core.reduction import build_reduction
from tests.daq.helpers import triax_channels


def test_exclusions_invalidity_and_recovery_are_each_said_once() -> None:
    table = ChannelTable.from_channels(triax_channels())
    events = HealthEvents(list(table.names))
    # one channel faulty: the rest still spans six DOF
    one = BlockReport(valid=True, cond=3.0, excluded=(2,), switched=True,
                      changes=(HealthChange(2, 100, "fault", "stuck"),))
    got = events.of_block(one, build_reduction(table, (2,)))
    assert [e.kind for e in got] == ["channel_excluded", "reduction"]
    assert got[0].data == {"channel": 2, "name": table.names[2], "cause": "stuck", "k": 100}
    assert events.valid
    # all but two channels gone: the measurement is invalid, said once
    many = tuple(range(2, table.n_channels))
    gone = BlockReport(valid=False, cond=0.0, excluded=many, switched=True)
    assert [e.kind for e in events.of_block(gone, build_reduction(table, many))] == [
        "measurement_invalid"]
    assert not events.valid
    again = events.of_block(gone, build_reduction(table, many))
    assert [e.kind for e in again] == []  # still invalid: nothing new to say
    # every channel back
    back = BlockReport(valid=True, cond=3.0, excluded=(), switched=True,
                       changes=(HealthChange(2, 900, "restored", ""),))
    kinds = [e.kind for e in events.of_block(back, build_reduction(table, ()))]
    assert kinds == ["channel_restored", "measurement_valid"] and events.valid
    events.reset(list(table.names))
    assert events.valid
