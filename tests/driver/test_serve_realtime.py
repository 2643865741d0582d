"""`microvib.driver.serve` schedules a driver as the simulated plant is scheduled: real-time
(the plant's SCHED_FIFO priority, locked memory, 1 ns slack) for a driver that serves
realtime pacing only, or when the lab asks (MICROVIB_REALTIME=1); applied before the
session opens, so zenoh's callback threads inherit it."""

from __future__ import annotations

from typing import Any

import pytest

import microvib.driver as kit
from microvib.driver import DriverConfig
from microvib.proto import realtime as rt


class _NoRouter:
    def __init__(self, *_: Any, **__: Any) -> None:
        raise ConnectionError("no router in this test")


@pytest.mark.parametrize(("pacing", "env", "applied"), [
    ("realtime", {}, True), ("any", {}, False), ("any", {"MICROVIB_REALTIME": "1"}, True),
    ("realtime", {"MICROVIB_REALTIME": "0"}, False)])
def test_serve_applies_realtime_scheduling_before_the_session(
        monkeypatch: pytest.MonkeyPatch, pacing: str, env: dict[str, str],
        applied: bool) -> None:
    monkeypatch.delenv("MICROVIB_REALTIME", raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    calls: list[str] = []
    monkeypatch.setattr(rt, "apply", lambda settings, role: (calls.append(role),
                                                             rt.RealtimeReport(role))[1])
    monkeypatch.setattr(kit, "Link", _NoRouter)
    with pytest.raises(ConnectionError):
        kit.serve(object(), DriverConfig(pacing=pacing))  # type: ignore[arg-type]
    assert calls == (["plant"] if applied else [])
