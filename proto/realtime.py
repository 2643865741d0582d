"""Real-time scheduling of a block process, applied by the process itself (so a container
or a hand-started service gets it too), as TwinCAT isolates its task.

Where the host permits it, a block process (the controller's task highest, then the
plant, the DAQ and the router; the UI never) runs under SCHED_FIFO at its role's
priority, with its memory locked (no page faults on the block path), a 1 ns timer
slack (the kernel's default 50 us slack is most of the lateness budget) and one BLAS
thread (`blas_threads`: waking OpenBLAS's workers cost a block milliseconds). Where it does
not (no privilege, or switched off), the process says so in one warning and runs under
normal scheduling.

Nothing may spin unboundedly under SCHED_FIFO: RT throttling (sched_rt_runtime_us)
stalls such a task for 50 ms each second. The controller's realtime clock sleeps until
shortly before each deadline and spins only the last margin (DeadlineSleeper: the margin
follows the measured sleep overshoot, 200 us with the kernel's default slack, tens of us
with a 1 ns slack under SCHED_FIFO, so the spin does not eat a fifth of a core); the plant
and the DAQ wait on their transport.

Applied only to realtime runs: in fast pacing the block processes run flat out by
design, and at FIFO priority they would starve everything else on the host.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

# The priorities of the roles (SCHED_FIFO 1..99): the PLC task above its I/O.
ROLE_PRIORITY = {"controller": 80, "plant": 70, "daq": 60, "router": 50}
ENV_SWITCH = "MICROVIB_REALTIME"  # "0": never; "1": as in a realtime run (lab sets it)
_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2


class RealtimeSettings(BaseModel):
    """Real-time scheduling of one process (applied in realtime runs only)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # None: in realtime runs (the controller's pace, or MICROVIB_REALTIME=1 from the lab);
    # True: always; False: never
    enabled: bool | None = None
    policy: Literal["fifo", "rr"] = "fifo"
    # None: the role's priority (ROLE_PRIORITY)
    priority: Annotated[int, Field(ge=1, le=98)] | None = None
    lock_memory: bool = True
    timer_slack_ns: Annotated[int, Field(ge=1, le=50_000_000)] = 1
    # CPUs the process may run on (empty: all)
    cpus: list[Annotated[int, Field(ge=0, le=4095)]] = []
    # how long a Python thread may hold the interpreter before another that waits gets it,
    # s (CPython's default 5 ms is five of the controller's 1 ms blocks)
    gil_switch_s: Annotated[float, Field(ge=1e-5, le=0.1)] = 5e-4
    # BLAS worker threads (None: leave the library's own count; see blas_threads)
    blas_threads: Annotated[int, Field(ge=1, le=256)] | None = 1


@dataclass
class RealtimeReport:
    """What `apply` did: each lever and, where one failed, why."""

    role: str
    policy: str = "other"
    priority: int = 0
    memory_locked: bool = False
    timer_slack_ns: int = 0
    cpus: list[int] = field(default_factory=list)
    gil_switch_s: float = 0.0
    blas_threads: int = 0  # 0: unchanged
    warnings: list[str] = field(default_factory=list)

    @property
    def realtime(self) -> bool:
        return self.policy in ("fifo", "rr")

    def summary(self) -> str:
        if not self.realtime:
            why = "; ".join(self.warnings) or "not a realtime run"
            return f"{self.role}: normal scheduling ({why})"
        return (f"{self.role}: SCHED_{self.policy.upper()} priority {self.priority}, memory "
                f"{'locked' if self.memory_locked else 'not locked'}, timer slack "
                f"{self.timer_slack_ns} ns, GIL switch {1e6 * self.gil_switch_s:.0f} us"
                + (f", CPUs {self.cpus}" if self.cpus else "")
                + (f", BLAS threads {self.blas_threads}" if self.blas_threads else "")
                + (f" ({'; '.join(self.warnings)})" if self.warnings else ""))


def switched_off(environ: dict[str, str] | None = None) -> bool:
    """True when MICROVIB_REALTIME=0 (or false/no/off) forbids real-time scheduling."""
    raw = (os.environ if environ is None else environ).get(ENV_SWITCH, "")
    return raw.strip().lower() in ("0", "false", "no", "off")


def wanted(settings: RealtimeSettings, realtime_run: bool,
           environ: dict[str, str] | None = None) -> bool:
    """Whether this process asks for real-time scheduling: as its settings say, by default
    in a realtime run (or when MICROVIB_REALTIME=1 says the lab runs one); never when
    MICROVIB_REALTIME=0."""
    if switched_off(environ):
        return False
    if settings.enabled is not None:
        return settings.enabled
    raw = (os.environ if environ is None else environ).get(ENV_SWITCH, "").strip().lower()
    return realtime_run or raw in ("1", "true", "yes", "on")


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def set_timer_slack(ns: int) -> bool:
    """The calling thread's timer slack (inherited by threads it starts)."""
    rc: int = _libc().prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0)
    return rc == 0


def lock_memory() -> str:
    """mlockall(current and future); "" on success, else the reason."""
    if _libc().mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
        return ""
    return os.strerror(ctypes.get_errno())


def set_fifo(priority: int, policy: str = "fifo") -> str:
    """The calling thread (and threads it starts afterwards) to SCHED_FIFO/RR at
    `priority`; "" on success, else the reason."""
    pol = os.SCHED_FIFO if policy == "fifo" else os.SCHED_RR
    try:
        os.sched_setscheduler(0, pol, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        return exc.strerror or str(exc)
    return ""


_BLAS_CALLS = {"set": ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                       "openblas_set_num_threads64_", "openblas_set_num_threads"),
               "get": ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                       "openblas_get_num_threads64_", "openblas_get_num_threads")}


def _blas_call(kind: str) -> Any:
    """The OpenBLAS function numpy loaded for kind ("set", "get"), or None."""
    maps = Path("/proc/self/maps")
    paths = sorted({ln.split()[-1] for ln in maps.read_text().splitlines()
                    if "openblas" in ln.lower() and ln.split()[-1].startswith("/")}) \
        if maps.exists() else []
    for path in paths:
        lib = ctypes.CDLL(path)  # already loaded by numpy: the same handle
        for name in _BLAS_CALLS[kind]:
            if hasattr(lib, name):
                return getattr(lib, name)
    return None


def blas_thread_count() -> int | None:
    """The OpenBLAS thread count of this process (None: no OpenBLAS found)."""
    get = _blas_call("get")
    return None if get is None else int(get())


def blas_threads(n: int) -> str:
    """Set the OpenBLAS that numpy loaded to n threads ('' when done, else why not).

    Why: on a small shared host a BLAS call of the realtime task that wakes OpenBLAS's
    worker threads ((1200,) @ (1200, 6) complex: a sweep's tracking window at 5 Hz) took
    7-20 ms instead of 40-100 us on one thread, and the workers run at normal priority
    under a SCHED_FIFO task. At runtime (not OPENBLAS_NUM_THREADS) so that a hand-started
    service gets it too, and in realtime runs only (fast runs keep their BLAS as it is)."""
    set_ = _blas_call("set")
    if set_ is None:
        return "no OpenBLAS thread setter in this process"
    set_(ctypes.c_int(n))
    return ""


def set_normal() -> None:
    """Back to SCHED_OTHER (the calling thread)."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def apply(settings: RealtimeSettings, role: str) -> RealtimeReport:
    """Apply the settings to the calling thread (call it in the main thread before the
    transport starts its threads, which then inherit the policy)."""
    report = RealtimeReport(role=role)
    if settings.enabled is False or switched_off():
        report.warnings.append("real-time scheduling switched off"
                               + (f" ({ENV_SWITCH}=0)" if switched_off() else ""))
        return report
    if settings.cpus:
        try:
            os.sched_setaffinity(0, settings.cpus)
            report.cpus = sorted(settings.cpus)
        except OSError as exc:
            report.warnings.append(f"CPU affinity {settings.cpus}: {exc.strerror}")
    if set_timer_slack(settings.timer_slack_ns):
        report.timer_slack_ns = settings.timer_slack_ns
    else:
        report.warnings.append("timer slack unchanged (prctl refused)")
    sys.setswitchinterval(settings.gil_switch_s)
    report.gil_switch_s = settings.gil_switch_s
    if settings.lock_memory:
        why = lock_memory()
        report.memory_locked = not why
        if why:
            report.warnings.append(f"memory not locked ({why})")
    if settings.blas_threads is not None:
        why = blas_threads(settings.blas_threads)
        report.blas_threads = 0 if why else settings.blas_threads
        if why:
            report.warnings.append(f"BLAS threads unchanged ({why})")
    priority = settings.priority or ROLE_PRIORITY.get(role, 10)
    why = set_fifo(priority, settings.policy)
    if why:
        report.warnings.append(f"SCHED_{settings.policy.upper()} refused ({why}): run as root "
                               "or grant CAP_SYS_NICE (and an rtprio limit)")
    else:
        report.policy, report.priority = settings.policy, priority
    return report


# --- the host check (`microvib doctor`, and the probe before a realtime run) --------------

PERIOD_S = 1e-3
WORK_S = 50e-6
SPIN_S = 200e-6
LATE_US = 100.0
P99_READY_US = 100.0
LATE_FRACTION_READY = 0.01


class DeadlineSleeper:
    """Sleep, then spin, to absolute deadlines (perf_counter s). `time.sleep` wakes late by
    its overshoot (here 45-50 us median, p99 140-155 us even under SCHED_FIFO with 1 ns
    timer slack: a VM's wake-up latency): the sleep ends `margin_s` before the deadline
    and the rest is spun. The margin follows the overshoot measured on every sleep, as a
    retransmission timer follows round trips: mean + 3 mean deviations + 10 us (averaged
    over ~64 sleeps), within [min_margin_s, max_margin_s]. A fixed 200 us margin spun
    150 us of every 1 ms block (a seventh of a core, with the GIL held); a wake-up later
    than the margin only makes that block late by the difference."""

    def __init__(self, min_margin_s: float = 20e-6, max_margin_s: float = 200e-6) -> None:
        self.min_margin_s, self.max_margin_s = min_margin_s, max_margin_s
        self.margin_s = max_margin_s  # until overshoots have been measured
        self._mean_s = max_margin_s / 2
        self._dev_s = max_margin_s / 4

    def until(self, deadline_s: float) -> float:
        """Return at or after deadline_s (the wake time, perf_counter s)."""
        now = time.perf_counter()
        if deadline_s - now > self.margin_s:
            target = deadline_s - self.margin_s
            time.sleep(target - now)
            now = time.perf_counter()
            over = now - target
            self._dev_s += (abs(over - self._mean_s) - self._dev_s) / 64
            self._mean_s += (over - self._mean_s) / 64
            self.margin_s = min(self.max_margin_s, max(
                self.min_margin_s, self._mean_s + 3 * self._dev_s + 10e-6))
        while now < deadline_s:
            now = time.perf_counter()
        return now


def _read(path: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return ""


def probe(seconds: float, fifo_priority: int | None) -> dict[str, float]:
    """Lateness of a 1 ms periodic task for `seconds`, in a thread of its own (under
    SCHED_FIFO at fifo_priority when given). Never spins more than SPIN_S + WORK_S per
    period, so RT throttling never has to step in."""
    n = max(int(seconds / PERIOD_S), 10)
    late = np.zeros(n)
    result: dict[str, Any] = {}

    def body() -> None:
        if fifo_priority is not None:
            why = set_fifo(fifo_priority)
            if why:
                result["error"] = why
                return
        set_timer_slack(1)
        sleeper = DeadlineSleeper(max_margin_s=SPIN_S)
        t0 = time.perf_counter() + PERIOD_S
        for i in range(n):
            deadline = t0 + i * PERIOD_S
            now = sleeper.until(deadline)
            late[i] = (now - deadline) * 1e6
            end = now + WORK_S
            while time.perf_counter() < end:
                pass

    thread = threading.Thread(target=body, name="doctor-probe", daemon=True)
    thread.start()
    thread.join(seconds * 3 + 5)  # bounded: a stalled probe is a finding, not a hang
    if "error" in result:
        return {"error": 1.0}
    return {"lateness_p50_us": float(np.percentile(late, 50)),
            "lateness_p99_us": float(np.percentile(late, 99)),
            "lateness_max_us": float(late.max()),
            "late_fraction": float(np.mean(late > LATE_US))}


def examine(seconds: float = 2.0) -> dict[str, Any]:
    """Every check and figure (the JSON of `microvib doctor --json`)."""
    reasons: list[str] = []
    advice: list[str] = []
    out: dict[str, Any] = {
        "cores": os.cpu_count() or 1,
        "cpus_allowed": sorted(os.sched_getaffinity(0)),
        "clocksource": _read("/sys/devices/system/clocksource/clocksource0/"
                             "current_clocksource"),
        "timer_slack_ns_default": int(_read("/proc/self/timerslack_ns") or 0),
        "sched_rt_runtime_us": int(_read("/proc/sys/kernel/sched_rt_runtime_us") or 0),
        "switched_off": switched_off(),
    }
    permitted: dict[str, str] = {}

    def try_fifo() -> None:  # in a throwaway thread: the caller stays as it is
        permitted["why"] = set_fifo(1)

    t = threading.Thread(target=try_fifo)
    t.start()
    t.join(5)
    out["fifo_permitted"] = not permitted.get("why", "no answer")
    out["fifo_refused_because"] = permitted.get("why", "")
    out["normal"] = probe(seconds, None)
    out["fifo"] = probe(seconds, ROLE_PRIORITY["controller"]) if out["fifo_permitted"] \
        else {"error": 1.0}
    if out["switched_off"]:
        reasons.append(f"real-time scheduling is switched off ({ENV_SWITCH}=0)")
        advice.append(f"unset {ENV_SWITCH} (or set it to 1)")
    if not out["fifo_permitted"]:
        reasons.append(f"SCHED_FIFO refused: {out['fifo_refused_because']}")
        advice.append("run as root or grant CAP_SYS_NICE and an rtprio limit "
                      "(docker: --cap-add SYS_NICE --ulimit rtprio=99)")
    if out["clocksource"] not in ("tsc", ""):
        advice.append(f"clocksource {out['clocksource']}: tsc is cheaper to read")
    if out["cores"] < 2:
        reasons.append("one core: the PLC task and its I/O cannot run at once")
    fifo = out["fifo"]
    if "lateness_p99_us" in fifo and not out["switched_off"]:
        if fifo["lateness_p99_us"] > P99_READY_US:
            reasons.append(f"FIFO probe lateness p99 {fifo['lateness_p99_us']:.0f} us "
                           f"> {P99_READY_US:.0f} us")
        if fifo["late_fraction"] > LATE_FRACTION_READY:
            reasons.append(f"FIFO probe: {100 * fifo['late_fraction']:.1f} % of periods over "
                           f"{LATE_US:.0f} us late")
        if reasons:
            advice.append("isolate a core for the lab (isolcpus, or cpus = [...] in the "
                          "services' [realtime] settings), stop other real-time work")
    out["realtime_ready"] = not reasons
    out["reasons"] = reasons
    out["advice"] = advice
    return out
