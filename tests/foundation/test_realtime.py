"""Real-time scheduling (proto/realtime.py) and the host check (`microvib doctor`).

The probes here run at most 0.2 s each and never spin more than 250 us per 1 ms period,
so a test under SCHED_FIFO cannot starve the machine."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest

from microvib.proto import realtime as rt


def test_realtime_is_asked_for_in_realtime_runs_only_unless_set() -> None:
    auto = rt.RealtimeSettings()
    assert rt.wanted(auto, realtime_run=True, environ={})
    assert not rt.wanted(auto, realtime_run=False, environ={})
    assert rt.wanted(auto, realtime_run=False, environ={rt.ENV_SWITCH: "1"})  # lab's runs
    assert not rt.wanted(auto, realtime_run=True, environ={rt.ENV_SWITCH: "0"})
    assert rt.wanted(rt.RealtimeSettings(enabled=True), False, environ={})
    assert not rt.wanted(rt.RealtimeSettings(enabled=False), True, environ={})


def test_switched_off_applies_nothing_and_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(rt.ENV_SWITCH, "0")
    report = rt.apply(rt.RealtimeSettings(), "plant")
    assert not report.realtime and "switched off" in report.summary()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_realtime_runs_use_one_blas_thread_and_fast_runs_keep_theirs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    before = rt.blas_thread_count()
    if before is None:
        pytest.skip("numpy here is not linked against OpenBLAS")
    monkeypatch.delenv(rt.ENV_SWITCH, raising=False)
    monkeypatch.setattr(rt, "set_fifo", lambda *a: "not in this test")  # scheduling stays
    monkeypatch.setattr(rt, "lock_memory", lambda: "not in this test")
    interval = sys.getswitchinterval()
    try:
        report = rt.apply(rt.RealtimeSettings(blas_threads=None), "daq")
        assert report.blas_threads == 0 and rt.blas_thread_count() == before
        report = rt.apply(rt.RealtimeSettings(), "daq")
        assert report.blas_threads == 1 and rt.blas_thread_count() == 1
        assert rt.blas_threads(2) == "" and rt.blas_thread_count() == 2
    finally:
        rt.blas_threads(before)
        sys.setswitchinterval(interval)


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_apply_sets_fifo_on_the_calling_thread_only() -> None:
    seen: dict[str, object] = {}

    def body() -> None:
        report = rt.apply(rt.RealtimeSettings(lock_memory=False), "daq")
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority
        seen["report"] = report
        rt.set_normal()

    interval = sys.getswitchinterval()
    t = threading.Thread(target=body)
    t.start()
    t.join(5)
    assert sys.getswitchinterval() == pytest.approx(5e-4)  # the GIL handed over sooner
    sys.setswitchinterval(interval)
    assert seen["policy"] == os.SCHED_FIFO and seen["priority"] == rt.ROLE_PRIORITY["daq"]
    assert seen["report"].timer_slack_ns == 1  # type: ignore[attr-defined]
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the test's own thread untouched


@pytest.mark.integration
def test_doctor_says_not_ready_and_why_when_switched_off() -> None:
    env = {**os.environ, rt.ENV_SWITCH: "0"}
    p = subprocess.run([sys.executable, "-m", "microvib", "doctor", "--json", "--seconds",
                        "0.2"], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 1, p.stderr
    report = json.loads(p.stdout)
    assert report["realtime_ready"] is False
    assert any(rt.ENV_SWITCH in r for r in report["reasons"])
    for key in ("lateness_p99_us", "lateness_max_us", "late_fraction"):
        assert key in report["normal"]
    assert {"cores", "clocksource", "sched_rt_runtime_us", "fifo_permitted"} <= set(report)


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_doctor_probe_under_fifo_reports_figures() -> None:
    report = rt.examine(0.2)
    assert report["fifo_permitted"]
    assert report["fifo"]["lateness_p50_us"] >= 0.0
    assert isinstance(report["realtime_ready"], bool)
