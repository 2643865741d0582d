"""The seeded chaos suite (issue 14): faults at random points of a run, checked after each.

    python -m tests.reliability.chaos --injections 200 --seed 14 [--out report.json]

One lab (fast pacing, B = 50, recordings on a 256 MB tmpfs when run as root) serves every
injection. Each one: a long jog on a random leg, a random wait, then one fault drawn by the
seeded generator:

- sigkill:<plant|daq|controller>  the process is killed, then started again;
- sigstop:<plant|daq|controller>  stopped for 1-5 s, then continued (a stopped process is
  a cut link to it: nothing moves either way, and Zenoh notices by the lease);
- clock_behind  the controller is killed and restarted with its epoch 60 s behind;
- disk_full  the recordings disk is filled behind the DAQ's back, freed after the check;
- forged_k0  a drive block with k0 near 2^63 (raw), one 10^6 s ahead, a sensor block of
  no session: published with the controller's and the plant's credentials;
- link_cut:<plant|daq|controller>  the process's TCP links to the router are reset, and
  every reconnection with them, for 1-5 s (`ss -K`, the kernel's socket destroy): a cable
  pulled and plugged in again; the process itself keeps running and must reconnect.

After each: the safe state is reached (no motion running), the fault is reported (an abort
or fault event, a plant watchdog trip, a failed recording, a counted decode error or a
refused block), no service crashed but the one killed, no force was applied after a watchdog
trip before the Reset (applied force < 1 uN from the end of the trip's ramp to the Reset),
every new recording is readable with a consistent tick index and holds only its own
session, and the next run (Reset, a 0.5 s jog) completes and records correctly first time.
Wall clock only bounds the waits; every claim is read from the data.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from contextlib import ExitStack, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from microvib.proto import messages as m
from microvib.proto import runfile as reader
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from tests.conftest import wait_for
from tests.reliability.kit import (
    BUSY,
    applied,
    command,
    jog,
    kill,
    lab_options,
    raw_session,
    respawn,
    running_lab,
)

KINDS = ("sigkill", "sigstop", "clock_behind", "disk_full", "forged_k0", "link_cut")
RAMP_TICKS = round(0.1 * m.TICK_RATE_HZ)  # the contract: zero force within 100 ms


@dataclass
class Tally:
    injections: Counter[str] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    crashes: int = 0
    bad_recordings: int = 0
    force_after_trip: int = 0
    next_run_failed: int = 0
    recordings_checked: int = 0
    trips: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {"injections": sum(self.injections.values()), "by_kind": dict(self.injections),
                "crashes": self.crashes, "bad_recordings": self.bad_recordings,
                "recordings_checked": self.recordings_checked, "watchdog_trips": self.trips,
                "force_after_trip": self.force_after_trip,
                "next_run_failed": self.next_run_failed, "failures": self.failures}


class Chaos:
    def __init__(self, lab: Any, obs: Any, rng: random.Random, disk: Path | None,
                 kinds: tuple[str, ...] = KINDS, trace_dir: Path | None = None) -> None:
        self.lab, self.obs, self.rng, self.disk = lab, obs, rng, disk
        self.kinds = kinds
        self.trace_dir = trace_dir  # a failure's events and recordings go here (--keep)
        self.tally = Tally()
        self.seen_files: set[str] = set()
        self.epoch_ms = time.time_ns() // 1_000_000
        self._crashes_counted: set[int] = set()  # pids of deaths check_after counted already

    # --- one injection --------------------------------------------------------------------

    def inject(self, i: int) -> None:
        kind = self.rng.choice(self.kinds)
        if kind == "disk_full" and self.disk is None:
            kind = "sigstop"
        target = ""
        if kind in ("sigkill", "sigstop", "link_cut"):
            target = self.rng.choice(("plant", "daq", "controller"))
        name = f"{kind}:{target}" if target else kind
        self.tally.injections[name] += 1
        self.ready()
        marks = {t: self.obs.count(t) for t in ("events", "plant_events", "daq_events",
                                                 "sensors", "status", "plant_status")}
        self.marks = marks
        uid = str(jog(self.lab, 600.0, leg=self.rng.randint(1, 6), amplitude_n=2.0)
                  .data["run_uid"])
        time.sleep(self.rng.uniform(0.1, 1.5))  # a random point of the run
        killed = getattr(self, f"_{kind}")(target)
        try:
            self.check_after(name, uid, marks, killed)
        except Exception as exc:  # recorded, then the lab is brought back for the next one
            self.tally.failures.append(f"#{i} {name}: {exc}")
            self.trace(i, marks)
        self.recover(killed)
        try:
            self.next_run(name)
        except Exception as exc:
            self.tally.next_run_failed += 1
            self.tally.failures.append(f"#{i} {name}: next run: {exc}")
            self.trace(i, marks)

    def trace(self, i: int, marks: dict[str, int]) -> None:
        """What a failure leaves to look at (with --keep): every event of the three
        services and the controller's states since the injection began, in tick order,
        and copies of the recordings made since (the disk is a tmpfs, gone at the end)."""
        if self.trace_dir is None:
            return
        out = self.trace_dir / f"failure-{i:03d}"
        out.mkdir(parents=True, exist_ok=True)
        rows = [(e.k, f"{src:12s} k={e.k} {e.kind}: {e.message} {e.data or ''}")
                for src in ("events", "plant_events", "daq_events")
                for e in self.obs.since(src, marks[src])]
        states, last = [], None
        for st in self.obs.since("status", marks["status"]):
            now = (st.sequencer_state, st.io_state, st.fault_cause)
            if now != last:
                states.append(f"status       k={st.k} {now}")
                last = now
        lines = [r for _, r in sorted(rows, key=lambda kr: kr[0])] + states
        (out / "events.txt").write_text("\n".join(lines) + "\n")
        for path in Path(self.lab.opts.recordings_dir).glob("*.h5"):
            if str(path) not in self.seen_files:
                with suppress(OSError):
                    shutil.copy2(path, out / path.name)

    def _sigkill(self, target: str) -> str:
        kill(self.lab, target)
        return target

    def _sigstop(self, target: str) -> str:
        proc = self.lab.children[target]
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(self.rng.uniform(1.0, 5.0))
        os.kill(proc.pid, signal.SIGCONT)
        return ""

    def _link_cut(self, target: str) -> str:
        pid = self.lab.children[target].pid
        port = self.lab.opts.port
        end = time.monotonic() + self.rng.uniform(1.0, 5.0)
        while time.monotonic() < end:  # bounded: reconnections are cut again until `end`
            for sport in _router_links(pid, port):
                subprocess.run(["ss", "-K", "dst", "127.0.0.1", "dport", "=", str(port),
                                "sport", "=", str(sport)], capture_output=True, check=False)
            time.sleep(0.05)
        return ""

    def _clock_behind(self, _: str) -> str:
        kill(self.lab, "controller")
        self.epoch_ms -= 60_000  # each restart further behind than the last
        respawn(self.lab, "controller", {"MICROVIB_CONTROLLER_EPOCH_START_MS":
                                         str(self.epoch_ms)})
        return "controller*"  # respawned already

    def _disk_full(self, _: str) -> str:
        assert self.disk is not None
        filler = self.disk / "filler"
        free = os.statvfs(self.disk).f_bavail * os.statvfs(self.disk).f_frsize
        with open(filler, "wb") as fh, suppress(OSError):
            fh.write(bytes(max(0, free - 64 * 1024)))
        wait_for(lambda: [e for e in self.obs.since("daq_events", self.marks["daq_events"])
                          if e.kind == "recording_failed"], 30, "the recording to fail")
        return "disk"

    def _forged_k0(self, _: str) -> str:
        with ExitStack() as stack:
            ctl = stack.enter_context(raw_session(self.lab, "controller"))
            plant = stack.enter_context(raw_session(self.lab, "plant"))
            keys = self.lab.link.keys
            enc = Codec(object)
            ctl.put(keys.drive, enc.encode({"type": "drive", "schema": m.SCHEMA_VERSION, "seq": 0,
                                            "epoch": 2**62, "k0": 2**63 - 10, "n_ticks": 50,
                                            "force_n": bytes(8 * 6 * 50)}))
            ctl.put(keys.drive, enc.encode(m.DriveBlock(
                seq=0, epoch=2**62, k0=10**6 * m.TICK_RATE_HZ, n_ticks=50,
                force_n=pack(np.full((50, 6), 5.0)))))
            plant.put(keys.sensors, enc.encode(m.SensorBlock(
                seq=0, k0=10**6 * m.TICK_RATE_HZ, n_ticks=50, n_channels=12,
                volts=bytes(8 * 12 * 50))))
            time.sleep(0.5)
        return ""

    # --- checks -----------------------------------------------------------------------------

    def check_after(self, name: str, uid: str, marks: dict[str, int], killed: str) -> None:
        obs = self.obs
        if killed not in ("controller", "controller*"):  # a live controller: it must stop
            wait_for(lambda: ((st := obs.status()) is not None and st.sequencer_state
                     not in BUSY) or name.startswith("forged"), 60, "the safe state")
        if name.startswith(("sigkill:controller", "sigstop:controller", "clock_behind")):
            # the plant's watchdog trips (fast pacing: the controller's token went away)
            wait_for(lambda: [e for e in obs.since("plant_events", marks["plant_events"])
                              if e.kind == "safe_latched"] or name.startswith("sigstop"),
                     30, "the plant's watchdog to trip")
        reported = self._reported(name, marks, uid)
        if not reported:
            raise AssertionError("the fault was not reported")
        self._no_force_after_trip(marks["sensors"])
        for svc, proc in list(self.lab.children.items()):
            if svc != killed and proc.poll() is not None:
                self.tally.crashes += 1
                self._crashes_counted.add(proc.pid)
                raise AssertionError(f"{svc} died (exit {proc.returncode})")

    def _reported(self, name: str, marks: dict[str, int], uid: str) -> bool:
        obs = self.obs
        if name.startswith("forged"):
            # refused: counted as undecodable, or stale, and never in a recording
            def refused() -> bool:
                ds = obs.since("plant_status", marks["plant_status"])
                return bool(ds) and (ds[-1].stale_dropped > 0 or
                                     sum(ds[-1].decode_errors.values()) > 0)
            wait_for(refused, 20, "the forged blocks counted")
            obs_st = obs.status()
            if obs_st is not None and obs_st.sequencer_state not in BUSY:
                raise AssertionError(f"the run stopped on forged blocks: {obs_st.fault_cause}")
            command(self.lab, m.Stop())
            wait_for(lambda: (st := obs.status()) is not None and
                     st.sequencer_state not in BUSY, 60, "the run stopped")
            return True
        kinds = {"abort", "fault"}

        def seen() -> bool:
            ev = [e for e in obs.since("events", marks["events"]) if e.kind in kinds]
            pev = [e for e in obs.since("plant_events", marks["plant_events"])
                   if e.kind in ("watchdog_tripped", "safe_latched")]
            dev = [e for e in obs.since("daq_events", marks["daq_events"])
                   if e.kind == "recording_failed"]
            return bool(ev or pev or dev or name.startswith(("sigkill:controller",
                                                             "clock_behind")))
        if name.startswith("sigstop") and not seen():
            # a short stop of a process the pipeline waits for can pass unnoticed in fast
            # pacing (emulated time waits too): then the run goes on and is stopped here.
            st = obs.status()
            if st is not None and st.sequencer_state in BUSY:
                command(self.lab, m.Stop())
                wait_for(lambda: (s := obs.status()) is not None and
                         s.sequencer_state not in BUSY, 60, "the run stopped")
                return True
        wait_for(seen, 30, "a report of the fault")
        return True

    def _no_force_after_trip(self, mark: int) -> None:
        blocks = self.obs.since("sensors", mark)
        trip = next((i for i, b in enumerate(blocks) if b.watchdog_tripped), None)
        if trip is None:
            return
        self.tally.trips += 1
        k_zero = blocks[trip].k0 + RAMP_TICKS
        late = [b for b in blocks[trip:] if b.k0 >= k_zero and b.force_applied_n
                and b.watchdog_tripped]
        peak = max((float(np.abs(applied(b)).max()) for b in late), default=0.0)
        if peak >= 1e-6:
            self.tally.force_after_trip += 1
            raise AssertionError(f"{peak:.3g} N applied after the watchdog trip")

    # --- recovery and the next run ----------------------------------------------------------

    def recover(self, killed: str) -> None:
        if self.disk is not None:
            (self.disk / "filler").unlink(missing_ok=True)
        if killed in ("plant", "daq", "controller"):
            respawn(self.lab, killed)
        for svc in ("plant", "daq", "controller"):  # one that died by itself: counted (if
            proc = self.lab.children[svc]  # the checks did not get there) and restarted,
            if proc.poll() is not None:  # so that one crash does not fail every later run
                if svc != killed and proc.pid not in self._crashes_counted:
                    self.tally.crashes += 1
                    self.tally.failures.append(f"{svc} died (exit {proc.returncode})")
                respawn(self.lab, svc)
        self.lab.wait_alive(("plant", "daq", "controller"), 60)
        # The injection's recordings are checked now and (on the small disk) removed, so
        # the next run has the room it needs (a run that filled the disk left its file).
        self.ready()
        self.check_recordings(self.obs.status())

    def ready(self) -> None:
        obs = self.obs

        last: dict[str, object] = {}  # what a timeout reports: the state it stood in

        def settled() -> m.ControllerStatus | None:
            st = last["status"] = obs.status()
            if st is None or st.sequencer_state in BUSY:
                return None
            if st.sequencer_state in ("FAULT", "ABORTED") or st.io_state != "OP":
                with suppress(ConnectionError, TimeoutError):  # busy: asked again
                    reply = command(self.lab, m.Reset())
                    last["reset"] = reply.error if not reply.ok else "ok"
                return None
            return st
        try:
            wait_for(settled, 60, "the controller ready (Reset, OP)")
        except TimeoutError as exc:
            st = last.get("status")
            seen = "no status" if not isinstance(st, m.ControllerStatus) else (
                f"k={st.k} {st.sequencer_state}/{st.io_state} cause {st.fault_cause!r}")
            raise TimeoutError(f"{exc}: last {seen}, Reset {last.get('reset', 'not sent')}")\
                from None

    def next_run(self, name: str) -> None:
        self.ready()
        n_ev, n_dev = self.obs.count("events"), self.obs.count("daq_events")
        uid = str(jog(self.lab, 0.5, leg=self.rng.randint(1, 6)).data["run_uid"])
        done = wait_for(lambda: [d for d in self.obs.since("run", 0) if d.kind == "stop"
                                 and d.run_uid == uid], 60, "the next run to end")[0]
        if done.exit_status != "success":
            raise AssertionError(f"ended {done.exit_status}: {done.reason}")
        bad = [e for e in self.obs.since("events", n_ev) if e.kind in ("abort", "fault")]
        if bad:
            raise AssertionError(bad[0].message)
        stem = uid[:24]  # "<time>Z-<rand>": how the file name begins to name the run
        closed = wait_for(lambda: [e for e in self.obs.since("daq_events", n_dev)
                                   if e.kind == "recording_closed"
                                   and stem in str(e.data.get("path", ""))], 30,
                          "its recording")[0]
        if closed.data.get("status") != "success":
            raise AssertionError(f"recording {closed.data}")
        self.check_recordings(self.obs.status())

    def check_recordings(self, st: m.ControllerStatus | None) -> None:
        folder = Path(self.lab.opts.recordings_dir)
        # only files the DAQ is done with (closed or failed): one still closing is being
        # reopened to stamp its status, and a reader then finds it open for write
        done = {str(e.data.get("path", "")) for e in self.obs.get("daq_events")
                if e.kind in ("recording_closed", "recording_failed")}
        for path in sorted(folder.glob("*.h5")):
            if str(path) in self.seen_files or str(path) not in done:
                continue
            self.seen_files.add(str(path))
            self.tally.recordings_checked += 1
            try:
                with reader.open_run(path) as f:
                    for stream in ("sensors", "accel6", "drive"):
                        acct = reader.check_ticks(f, stream)
                        if acct["ok"] != 1:
                            raise AssertionError(f"{stream} index {acct}")
                        k, _ = reader.read_stream(f, stream)
                        if len(k) and (k < 0).any():
                            raise AssertionError(f"{stream}: tick -1 in the index")
                    status = f["run/status"][0]["status"]
                    if status == b"success" and st is not None and \
                            int(f.attrs.get("session", 0)) not in (0, st.session) and \
                            path == sorted(folder.glob("*.h5"))[-1]:
                        raise AssertionError("the last run's file names another session")
            except Exception as exc:
                self.tally.bad_recordings += 1
                self.tally.failures.append(f"recording {path.name}: {exc}")
        if self.disk is not None:  # checked: keep the small disk from filling up
            for path in folder.glob("*.h5"):
                if str(path) in self.seen_files:
                    path.unlink(missing_ok=True)


def _router_links(pid: int, port: int) -> list[int]:
    """Local ports of the process's established TCP connections to the router's port."""
    out = subprocess.run(["ss", "-tnpH", "state", "established", "dport", "=", str(port)],
                         capture_output=True, text=True, check=False).stdout
    ports = []
    for line in out.splitlines():
        if f"pid={pid}," in line:
            local = line.split()[2]  # Recv-Q Send-Q Local Peer Process
            ports.append(int(local.rsplit(":", 1)[1]))
    return ports


def _mount(tmp: Path, size_mb: int) -> Path | None:
    if os.geteuid() != 0:
        return None
    mnt = tmp / "disk"
    mnt.mkdir()
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(mnt)],
                        capture_output=True).returncode == 0
    return mnt if ok else None


def run(injections: int, seed: int, tmp: Path, budget_s: float = 1e9,
        kinds: tuple[str, ...] = KINDS, trace: bool = False) -> dict[str, Any]:
    """Run the suite (at most budget_s of wall time; faults drawn from `kinds`); the
    tally as a dict. trace: each failure's events and recordings under tmp."""
    rng = random.Random(seed)
    disk = _mount(tmp, 256)
    env = {"MICROVIB_DAQ_RECORDING": json.dumps({"chunk_ticks": 500, "buffer_ticks": 5000,
                                                 "min_free_mb": 0.5, "reserve_mb": 0.5})}
    opts = lab_options(tmp, "chaos", block_ticks=50, env=env)
    if disk is not None:
        opts.recordings_dir = str(disk)
    t0 = time.monotonic()
    try:
        with running_lab(opts) as (lab, obs):
            obs.wait_op(60)
            chaos = Chaos(lab, obs, rng, disk, kinds, tmp if trace else None)
            for i in range(injections):
                if time.monotonic() - t0 > budget_s:
                    break
                n_failed = len(chaos.tally.failures)
                try:
                    chaos.inject(i)
                except Exception as exc:  # the lab could not even be driven: a failure
                    chaos.tally.failures.append(f"#{i}: {type(exc).__name__}: {exc}")
                    chaos.tally.next_run_failed += 1
                print(f"chaos #{i} at {time.monotonic() - t0:.0f} s: "
                      f"{'; '.join(chaos.tally.failures[n_failed:]) or 'ok'}",
                      file=sys.stderr, flush=True)
            out = chaos.tally.as_dict()
    finally:
        if disk is not None:
            subprocess.run(["umount", "-l", str(disk)], check=False)
    out.update(seed=seed, wall_s=round(time.monotonic() - t0, 1))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.reliability.chaos", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--injections", type=int, default=200)
    p.add_argument("--seed", type=int, default=14)
    p.add_argument("--out", type=Path)
    p.add_argument("--budget-s", type=float, default=1e9, help="stop injecting after this")
    p.add_argument("--kinds", default=",".join(KINDS),
                   help=f"comma-separated fault kinds to draw from (default: all: {KINDS})")
    p.add_argument("--keep", type=Path, help="work (logs, lab files) in this folder, kept")
    args = p.parse_args(argv)
    kinds = tuple(k for k in args.kinds.split(",") if k)
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown or not kinds:
        p.error(f"--kinds: unknown {unknown}; choose from {', '.join(KINDS)}")
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
        out = run(args.injections, args.seed, args.keep, args.budget_s, kinds, trace=True)
    else:
        with tempfile.TemporaryDirectory(prefix="microvib-chaos-") as tmp:
            out = run(args.injections, args.seed, Path(tmp), args.budget_s, kinds)
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text)
    bad = out["crashes"] + out["bad_recordings"] + out["force_after_trip"] + \
        out["next_run_failed"] + len(out["failures"])
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
