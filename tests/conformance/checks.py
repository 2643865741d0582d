"""The conformance checks, one function per rule of the plant contract (proto/README.md,
DRIVER_GUIDE.md). Each talks to a plant through a Harness only and fails with an
AssertionError whose message starts with the rule's name in brackets, e.g.
"[watchdog-ramp] ...", so that a broken driver learns which rule it broke
(tests/conformance/test_mutants.py proves every check can fail).

Pacing profiles: `plant.realtime` False (fast, the default: simulators) or True (the
`--realtime` profile for hardware: every block is a realtime one, sent at 1x).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from microvib.driver.rules import EVENT_FIELDS
from microvib.proto import messages as m
from tests.conformance.harness import FS, Harness

T = TypeVar("T")
_last_epoch = [0]


def rule(name: str, ok: object, message: str) -> None:
    """Fail naming the rule when `ok` is falsy."""
    if not ok:
        raise AssertionError(f"[{name}] {message}")


def wait_rule(name: str, fn: Callable[[], T | None], timeout_s: float, what: str) -> T:
    """fn's first truthy value within timeout_s; else fail naming the rule."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = fn()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"[{name}] no {what} within {timeout_s:g} s")
        time.sleep(0.01)


def fresh_epoch() -> int:
    """A new master session: epochs grow, on the controller's scale (ms since 1970)."""
    _last_epoch[0] = max(_last_epoch[0] + 1, time.time_ns() // 1_000_000)
    return _last_epoch[0]


def _forces(b: m.SensorBlock) -> np.ndarray:
    return b.force_applied_n_array()


def _volts(b: m.SensorBlock) -> np.ndarray:
    return b.volts_array()


def _geometry(info: m.PlantInfo) -> tuple[np.ndarray, np.ndarray]:
    """(rows (C, 6): channel per accel6 at O, sensitivities (C,) V/(m/s^2))."""
    rows = [np.hstack([ch.direction, np.cross(ch.position_m, ch.direction)])
            for ch in info.channels]
    return np.array(rows), np.array([ch.sensitivity_v_per_m_s2 for ch in info.channels])


def _wrench_forces(info: m.PlantInfo, wrench: np.ndarray) -> np.ndarray:
    """Leg forces (6,) N whose wrench at O is `wrench` (J^T f = w)."""
    jac = info.jacobian_array()
    return np.linalg.solve(jac.T, wrench)


def one_answer_per_block(plant: Harness, block_ticks: int) -> None:
    info = plant.info()
    epoch, k0, n_blocks = fresh_epoch(), 10_000 * block_ticks, 24
    rng = np.random.default_rng(block_ticks)
    blocks = [rng.uniform(-1, 1, (block_ticks, 6)) for _ in range(n_blocks)]
    answers = plant.run_blocks(epoch, k0, blocks)
    time.sleep(0.2)  # any duplicate would have arrived by now
    for n, b in enumerate(answers):
        rule("one-answer", len(plant.answers(b.k0, epoch)) == 1,
             f"drive block k0={b.k0} got {len(plant.answers(b.k0, epoch))} sensor blocks")
        rule("one-answer", b.k0 == k0 + n * block_ticks and b.n_ticks == block_ticks,
             f"answer {n}: k0={b.k0}, n_ticks={b.n_ticks}: not the drive block's")
        rule("one-answer", b.n_channels == len(info.channels) and not b.free_running,
             f"answer {n}: {b.n_channels} channels, free_running={b.free_running}")
        volts = np.frombuffer(b.volts, "<f8")
        rule("one-answer", volts.size == block_ticks * b.n_channels
             and np.all(np.isfinite(volts)), f"answer {n}: volts not (n_ticks, C) finite")
        if b.force_applied_n:
            rule("one-answer", len(b.force_applied_n) == 8 * 6 * block_ticks,
                 f"answer {n}: force_applied_n not (n_ticks, 6)")
        rule("endstop-flags", b.endstop_legs == 0 and b.saturated_legs == 0,
             f"answer {n}: end stop {b.endstop_legs:#x} / saturation {b.saturated_legs:#x} "
             "flagged at +/-1 N")
    seqs = [b.seq for b in answers]
    rule("one-answer", seqs == sorted(seqs) and len(set(seqs)) == len(seqs),
         "seq must grow by block")
    lat = plant.latencies(answers)
    # realtime: the harness puts up to 4 blocks ahead; each is answered when its ticks are due.
    # 60 ms: well inside the PLC's 100 ms feedback watchdog, and far from what a loaded
    # 2-core host adds to a prompt answer (15.7 ms median measured beside a full suite)
    limit_s = 0.060 + (4 * block_ticks / FS if plant.realtime else 0.0)
    rule("answer-latency", float(np.median(lat)) < limit_s,
         f"median {1e3 * float(np.median(lat)):.1f} ms from a drive block to its answer "
         f"(limit {1e3 * limit_s:.0f} ms): answer each block as soon as its ticks are done")


def watchdog_after_stop(plant: Harness, epoch: int, first: int, k_end: int,
                        held_n: np.ndarray, quiet: np.ndarray | None) -> None:
    """Free-running, trip and ramp after the last fresh block (ending at k_end), held_n the
    held command (6,); quiet: volts (n, C) of the plant at rest, for the sensor check."""
    info = plant.info()
    wd = info.watchdog_s * FS
    fr = wait_rule("watchdog-free-run", lambda: [
        b for b in plant.since(first, epoch) if b.free_running
        and b.k0 + b.n_ticks > k_end + 2 * wd + 0.05 * FS], 10.0,
        "free-running sensor blocks past twice the watchdog time after the drive stopped "
        "(keep sampling on your own clock when the controller is gone)")
    free = [b for b in plant.since(first, epoch) if b.free_running]
    rule("watchdog-free-run", free[0].k0 == k_end,
         f"the first free-running block starts at {free[0].k0}, not at {k_end}")
    rule("watchdog-free-run", all(b.k0 + b.n_ticks == c for b, c in
                                  zip(free, [b.k0 for b in free][1:], strict=False)),
         "free-running blocks must be contiguous")
    tripped = [b for b in free if b.watchdog_tripped]
    rule("watchdog-trip", tripped and tripped[0].k0 <= k_end + wd + 2 * free[0].n_ticks,
         f"watchdog_tripped not set within watchdog_s = {info.watchdog_s:g} s")
    rule("watchdog-trip", not any(b.watchdog_tripped for b in free
                                  if b.k0 + b.n_ticks <= k_end + 0.9 * wd),
         "watchdog_tripped set before watchdog_s")
    zero_by = k_end + round(0.1 * FS)  # the contract: zero within 100 ms of the last fresh
    late = [b for b in fr if b.k0 >= zero_by]
    peak = float(np.abs(held_n).max())
    if late[0].force_applied_n:
        f = np.abs(np.vstack([_forces(b) for b in late])).max()
        rule("watchdog-ramp", f < 1e-3 * peak, f"force_applied_n {f:.3g} N after 100 ms "
             f"(held {peak:g} N): ramp the forces to zero")
        early = [b for b in free if b.force_applied_n and b.k0 + b.n_ticks < k_end + 0.5 * wd]
        if early:
            rule("watchdog-ramp", np.abs(_forces(early[0])).max() > 0.5 * peak,
                 "the held command must stay until the watchdog trips")
        return
    if quiet is None:
        return
    # No force report: the sensors' offset from rest under the held force must be gone.
    base = quiet.mean(0)
    held = np.abs(np.vstack([_volts(b) for b in free[:2]]).mean(0) - base).max()
    after = np.abs(np.vstack([_volts(b) for b in late]).mean(0) - base).max()
    noise = float(quiet.std(0).max()) + 1e-12
    if held > 20 * noise:  # a stiff rig shows no static response: undecidable from sensors
        rule("watchdog-ramp", after < 0.05 * held, f"the sensors still show {after:.3g} V of "
             f"the held command's {held:.3g} V after 100 ms: ramp the forces to zero")


def quiet_volts(plant: Harness, epoch: int, k0: int, n_blocks: int = 4) -> np.ndarray:
    """Volts (n, C) under zero drive (the plant at rest)."""
    out = plant.run_blocks(epoch, k0, [np.zeros((50, 6))] * n_blocks)
    return np.vstack([_volts(b) for b in out[1:]])


def sensor_response(plant: Harness) -> None:
    """A vertical force at O (sine at a mid-band frequency): the declared channel table must
    explain the volts as a rigid-body accel6, dominated by z, of the model's sign and size."""
    info = plant.info()
    f_hz = 5000.0 / round(5000.0 / float(np.sqrt(info.band_hz[0] * info.band_hz[1])))
    unit = _wrench_forces(info, np.array([0, 0, 1.0, 0, 0, 0]))  # legs per N of Fz
    fz = 0.2 * info.limits.continuous_force_n / np.abs(unit).max()  # N at O
    legs = fz * unit
    k = np.arange(5000)
    drive = np.sin(2 * np.pi * f_hz * k / FS)[:, None] * legs
    ans = plant.run_blocks(fresh_epoch(), 0, [drive[i:i + 250] for i in range(0, 5000, 250)])
    v = np.vstack([_volts(b) for b in ans])[2500:]
    rows, sens = _geometry(info)
    basis = np.exp(-2j * np.pi * f_hz * k[2500:] / FS)
    phasor = 2 * (v / sens).T @ basis / basis.size                     # (C,) m/s^2
    rule("sensor-response", np.abs(phasor).max() > 0, "no response at all to a drive of "
         f"{np.abs(legs).max():.3g} N per leg at {f_hz:.4g} Hz (zero volts?)")
    a6, *_ = np.linalg.lstsq(rows, phasor, rcond=None)
    resid = np.linalg.norm(rows @ a6 - phasor) / np.linalg.norm(phasor)
    rule("sensor-response", resid < 0.2, f"the volts are not a rigid-body motion through the "
         f"declared channels (residual {100 * resid:.0f} %): check directions, positions, "
         "signs and sensitivities")
    rule("sensor-response", abs(a6[2]) > 3 * np.abs(a6[:2]).max(), "a vertical force at O "
         f"moved x/y more than z: accel6 {np.round(np.abs(a6[:3]), 4)}")
    if info.model_m and info.model_c and info.model_k:
        mk, c, kk = (np.frombuffer(b, "<f8").reshape(6, 6)
                     for b in (info.model_m, info.model_c, info.model_k))
        w = 2 * np.pi * f_hz
        # the drive is fz sin(w t): phasor -1j fz on the cosine reference of `basis`
        pred = -w**2 * np.linalg.solve(kk - w**2 * mk + 1j * w * c,
                                       [0, 0, -1j * fz, 0, 0, 0])[2]
        ratio = a6[2] / pred
        rule("sensor-response", 0.5 < abs(ratio) < 2 and abs(np.angle(ratio)) < np.pi / 4,
             f"z response {abs(a6[2]):.3g} m/s^2 at {np.degrees(np.angle(a6[2])):.0f} deg, "
             f"the model predicts {abs(pred):.3g} at {np.degrees(np.angle(pred)):.0f} deg: "
             "wrong sign or magnitude")


def sampling_order(plant: Harness) -> None:
    """A one-tick force pulse at tick j: sample j is taken before it acts, so only samples
    from j + 1 on may respond."""
    info = plant.info()
    legs = _wrench_forces(info, np.array([0, 0, 1.0, 0, 0, 0]))
    legs *= 0.5 * info.limits.peak_force_n / np.abs(legs).max()
    j, blocks = 150, [np.zeros((250, 6)) for _ in range(3)]
    blocks[1][j] = legs
    ans = plant.run_blocks(fresh_epoch(), 0, blocks)
    v = _volts(ans[1])
    dev = np.abs(v - v[:j - 10].mean(0))
    ch = int(np.argmax(dev[j:j + 30].max(0)))
    later = dev[j + 1:j + 30, ch].max()
    rule("sampling-order", dev[j:j + 30, ch].max() > 0, "no response to a force pulse")
    rule("sampling-order", dev[j, ch] < 0.2 * later, f"sample {j} already shows the force "
         f"pulse of tick {j} ({dev[j, ch]:.3g} V, later samples {later:.3g} V): take each "
         "sample before that tick's command acts")


def gap_is_stepped(plant: Harness) -> None:
    """A drive block beyond the next tick: the missing ticks are published as free-running
    blocks (held command), contiguous, before the block's own answer; a `gap` event."""
    epoch, n_ev, first = fresh_epoch(), len(plant.events), plant.count()
    plant.run_blocks(epoch, 0, [np.zeros((50, 6))] * 2)
    after = plant.run_blocks(epoch, 220, [np.zeros((50, 6))])
    mine = [b for b in plant.since(first, epoch) if b.k0 < 270]
    ks = sorted((b.k0, b.n_ticks, b.free_running) for b in mine)
    fill = [(k, n) for k, n, fr in ks if fr and 100 <= k < 220]
    rule("gap-fill", sum(n for _, n in fill) == 120 and fill[0][0] == 100,
         f"ticks 100..220 of a gap must be published as free-running blocks; got {fill}")
    rule("gap-fill", not after[0].free_running, "the block after the gap is driven")
    gaps = wait_rule("gap-fill", lambda: [e for e in plant.events[n_ev:] if e.kind == "gap"],
                     3.0, "`gap` event")
    rule("gap-fill", gaps[0].data.get("ticks") == 120, f"gap event data {gaps[0].data}")


def refuses_fast_blocks(plant: Harness) -> None:
    """Realtime profile: a fast block is refused with a `pacing_refused` event, unanswered."""
    epoch, n_ev = fresh_epoch(), len(plant.events)
    plant.drive(epoch, 0, np.zeros((50, 6)), realtime=False)
    wait_rule("realtime-pacing", lambda: [e for e in plant.events[n_ev:]
                                          if e.kind == "pacing_refused"], 3.0,
              "`pacing_refused` event for a fast drive block")
    rule("realtime-pacing", not plant.answers(0, epoch), "a fast block was answered")


def events_are_documented(plant: Harness) -> None:
    """Every plant event so far: source plant, a documented kind, its severity and fields."""
    rule("event-fields", plant.events, "no plant events at all (watchdog, stale, gap...)")
    for e in plant.events:
        rule("event-fields", e.source == "plant" and e.message, f"event {e.kind}: source "
             f"{e.source!r}, message {e.message!r}")
        rule("event-fields", e.kind in EVENT_FIELDS, f"undocumented event kind {e.kind!r}")
        severity, keys = EVENT_FIELDS[e.kind]
        rule("event-fields", e.severity == severity, f"event {e.kind}: severity "
             f"{e.severity}, documented {severity}")
        missing = [k for k in keys if k not in e.data]
        rule("event-fields", not missing, f"event {e.kind}: data lacks {missing}")


def _model(info: m.PlantInfo) -> tuple[np.ndarray, np.ndarray] | None:
    """(K (6, 6), J (6, 6)) of the declared model, None when the plant declares none."""
    model = info.model_arrays()
    return None if model is None else (model[2], info.jacobian_array())


def endstop_push(info: m.PlantInfo) -> tuple[np.ndarray, int] | str:
    """A static vertical push that the declared model puts at twice the stroke on its
    furthest leg: (leg forces (6,) N, the legs mask beyond 1.2 strokes), or why none can
    be made (no model, or the stroke is out of reach within 80 % of the peak force)."""
    model = _model(info)
    if model is None:
        return "the plant declares no model (model_k): the push to its end stops is unknown"
    kk, jac = model
    unit = _wrench_forces(info, np.array([0, 0, 1.0, 0, 0, 0]))
    dl = jac @ np.linalg.solve(kk, jac.T @ unit)  # leg strokes (m) per N of Fz
    scale = 2.0 * info.limits.stroke_m / np.abs(dl).max()
    legs = scale * unit
    if np.abs(legs).max() > 0.8 * info.limits.peak_force_n:
        return (f"the stroke needs {np.abs(legs).max():.3g} N on a leg, beyond 80 % of the "
                f"peak force {info.limits.peak_force_n:g} N")
    beyond = np.abs(scale * dl) > 1.2 * info.limits.stroke_m
    return legs, int(np.sum(beyond << np.arange(6)))


def endstops(plant: Harness) -> None:
    """A slow static push to twice the stroke (by the declared model) and back: the legs
    beyond their stroke are flagged in `endstop_legs` while pushed and clear after, with an
    `endstop` event (error) whose data names the legs and the tick."""
    info = plant.info()
    push = endstop_push(info)
    if isinstance(push, str):
        import pytest

        pytest.skip(push)
    legs, expected = push
    # ramps of 1 s (quasi-static beside modes of a few Hz), 1.5 s held, 0.5 s at rest
    n_ramp, n_hold, n_rest = FS, 3 * FS // 2, FS // 2
    up = 0.5 - 0.5 * np.cos(np.pi * np.arange(n_ramp) / n_ramp)
    shape = np.concatenate([up, np.ones(n_hold), up[::-1], np.zeros(n_rest)])
    drive = shape[:, None] * legs
    epoch, n_ev, k0 = fresh_epoch(), len(plant.events), 0
    ans = plant.run_blocks(epoch, k0, [drive[i:i + 250] for i in range(0, drive.shape[0], 250)],
                           timeout_s=60.0)
    held = [b for b in ans if n_ramp + FS // 2 <= b.k0 < n_ramp + n_hold]
    flagged = int(np.bitwise_or.reduce([b.endstop_legs for b in held]))
    rule("endstop-flags", flagged & expected == expected, f"pushed to twice the stroke on "
         f"legs {expected:#x} (by the declared model), endstop_legs shows {flagged:#x}: flag "
         "every leg at its end stop")
    rule("endstop-flags", ans[-1].endstop_legs == 0, f"still flagged {ans[-1].endstop_legs:#x} "
         "at rest after the push: clear the flags when the legs leave the end stops")
    evs = wait_rule("event-fields", lambda: [e for e in plant.events[n_ev:]
                                             if e.kind == "endstop"], 3.0, "`endstop` event")
    legs_ev = int(np.bitwise_or.reduce([int(e.data.get("legs", 0)) for e in evs]))
    rule("event-fields", legs_ev & expected == expected and evs[0].severity == "error",
         f"endstop events name legs {legs_ev:#x} (expected {expected:#x}), severity "
         f"{evs[0].severity}")
    k_ev = int(evs[0].data.get("k0", -1))
    rule("event-fields", k0 <= k_ev < k0 + drive.shape[0], f"endstop event at k0={k_ev}, "
         f"outside the push's ticks [{k0}, {k0 + drive.shape[0]})")


def master_lost(plant: Harness) -> None:
    """The controller's token goes: free-run, trip, ramp; then blocks of its epoch are stale
    (held up on the way), and a master with a new epoch is followed again."""
    epoch, held = fresh_epoch(), 1.5
    quiet = quiet_volts(plant, epoch, 0)
    first = plant.count()
    answers = plant.run_blocks(epoch, 200, [np.full((100, 6), held) for _ in range(5)])
    if not plant.realtime:
        time.sleep(0.3)  # fast pacing: an idle master holds time, the plant waits
        rule("hold-while-idle", not [b for b in plant.since(first, epoch) if b.free_running],
             "free-running while the controller's token is present (fast pacing: wait)")
    k_end = answers[-1].k0 + answers[-1].n_ticks
    plant.lose_master()
    try:
        watchdog_after_stop(plant, epoch, first, k_end, np.full(6, held), quiet)
    finally:
        plant.become_master()
    n = plant.count()
    k_plant = max(b.k0 + b.n_ticks for b in plant.since(first))
    # realtime: a block whose ticks are over; fast: any block of the old epoch
    for k0 in (k_end,) if plant.realtime else (k_end, k_plant + 1000):
        plant.drive(epoch, k0, np.full((50, 6), held))
    resumed = plant.run_blocks(fresh_epoch(), 0, [np.zeros((50, 6))] * 2)
    rule("watchdog-trip", not resumed[-1].watchdog_tripped and not resumed[-1].free_running,
         "a new epoch must clear the watchdog")
    rule("stale-after-trip", not [b for b in plant.since(n) if not b.free_running
                                  and b.drive_epoch == epoch],
         "a block of the lost controller's epoch was applied after the watchdog tripped")


def realtime_stop(plant: Harness) -> None:
    """Realtime blocks stop (the controller's token stays): free-run, trip, ramp; blocks of
    the same epoch ahead of the plant's clock are answered at zero force with the watchdog
    still tripped (the latched safe state), until a block of a newer motion clears it."""
    epoch, held = fresh_epoch(), 2.0
    quiet = quiet_volts(plant, epoch, 0)
    first = plant.count()
    blocks = [np.full((50, 6), held) for _ in range(10)]
    answers = plant.run_blocks(epoch, 200, blocks, realtime=True)
    k_end = answers[-1].k0 + answers[-1].n_ticks
    watchdog_after_stop(plant, epoch, first, k_end, np.full(6, held), quiet)
    # the master comes back (same epoch and motion, its clock ran on): answered, but the
    # legs stay at zero force and the sensor blocks say so
    k_back = max(b.k0 + b.n_ticks for b in plant.since(first, epoch))
    back = plant.run_blocks(epoch, k_back + 500, [np.full((50, 6), held)] * 3, realtime=True)
    rule("safe-latch", all(b.watchdog_tripped and not b.free_running for b in back),
         "after a watchdog trip, blocks of the same motion must be answered with "
         "watchdog_tripped set (latched safe state)")
    if back[-1].force_applied_n:
        f = float(np.abs(np.vstack([_forces(b) for b in back])).max())
        rule("safe-latch", f < 1e-3 * held, f"{f:.3g} N applied after the watchdog trip "
             "before a new motion")
    # a new motion (the operator's Reset and start): driven again, watchdog clear
    k_new = back[-1].k0 + back[-1].n_ticks
    new = plant.run_blocks(epoch, k_new, [np.zeros((50, 6))] * 3, realtime=True,
                           motion=epoch + 1)
    rule("watchdog-trip", not new[-1].watchdog_tripped and not new[-1].free_running,
         "a block of a new motion after the trip must clear the watchdog")
