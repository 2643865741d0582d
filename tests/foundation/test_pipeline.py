"""Integration over loopback: the router and the four services as real subprocesses.

A sine on one leg (Jog) for 10 emulated seconds: every drive block reaches the plant, every
sensor block the DAQ, every accel6 block the controller, with contiguous tick indices; the
same run twice in fast pacing gives byte-identical accel6 data.
"""

from __future__ import annotations

import hashlib
import itertools
import threading
from pathlib import Path

import numpy as np
import pytest

from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.transport import send_command
from tests.conftest import free_port, wait_for

pytestmark = pytest.mark.integration
JOG_S = 10.0
BUSY = ("RUNNING", "RAMP_UP", "RAMP_DOWN", "JOGGING")


class Observer:
    """Subscribes to the three block topics and keeps every block's ticks and bytes."""

    def __init__(self, lab: Lab) -> None:
        assert lab.link is not None
        link = lab.link
        self.lock = threading.Lock()
        self.blocks: dict[str, list[tuple[int, int, bytes]]] = {"drive": [], "sensors": [],
                                                                 "accel6": []}
        self.status: m.ControllerStatus | None = None
        self.subs = [
            link.subscribe(link.keys.drive, Codec(m.DriveBlock),
                           lambda b: self._add("drive", b.k0, b.n_ticks, b.force_n)),
            link.subscribe(link.keys.sensors, Codec(m.SensorBlock),
                           lambda b: self._add("sensors", b.k0, b.n_ticks, b.volts)),
            link.subscribe(link.keys.accel6, Codec(m.Accel6Block),
                           lambda b: self._add("accel6", b.k0, b.n_ticks, b.accel)),
            link.subscribe(link.keys.controller_status, Codec(m.ControllerStatus),
                           self._on_status),
        ]

    def _add(self, topic: str, k0: int, n: int, data: bytes) -> None:
        with self.lock:
            self.blocks[topic].append((k0, n, data))

    def _on_status(self, st: m.ControllerStatus) -> None:
        self.status = st

    def keep_from(self, k: int) -> None:
        with self.lock:
            for topic, blocks in self.blocks.items():
                self.blocks[topic] = [b for b in blocks if b[0] >= k]

    def ticks(self, topic: str) -> list[int]:
        with self.lock:
            return [k0 for k0, _, _ in self.blocks[topic]]


def _contiguous(blocks: list[tuple[int, int, bytes]]) -> bool:
    return all(b[0] + b[1] == c[0] for b, c in itertools.pairwise(blocks))


def run_jog(tmp_path: Path, name: str) -> tuple[Observer, str]:
    opts = LabOptions(port=free_port(), rig_key=f"pipe{name}", pace="fast",
                      ui_port=free_port(), log_dir=tmp_path / f"logs-{name}",
                      recordings_dir=str(tmp_path / f"runs-{name}"))
    with Lab(opts) as lab:
        obs = Observer(lab)
        assert lab.link is not None
        wait_for(lambda: obs.status is not None and obs.status.io_state == "OP", 30,
                 "controller OP")
        # The I/O bring-up may lose a block to a DAQ still subscribing; the jog may not.
        before = send_command(lab.link, m.GetStatus()).data["counters"]
        reply = send_command(lab.link, m.Jog(leg=2, freq_hz=7.0, amplitude_n=2.0,
                                             duration_s=JOG_S))
        assert reply.ok, reply.error
        k_before = int(reply.data["k"])  # the tick the jog starts at (the held clock)
        n_ticks = int(JOG_S * m.TICK_RATE_HZ)
        wait_for(lambda: obs.status is not None and obs.status.k >= k_before + n_ticks
                 and obs.status.sequencer_state not in BUSY
                 and obs.ticks("accel6")[-1:] == obs.ticks("drive")[-1:], 120, "jog done")
        st = obs.status
        assert st is not None
        assert st.counters.get("feedback_missing", 0) == before.get("feedback_missing", 0)
        for sub in obs.subs:
            sub.undeclare()
        obs.keep_from(k_before)  # the I/O start-up may precede the observer's subscriptions
    with obs.lock:
        digest = hashlib.sha256(b"".join(b[2] for b in obs.blocks["accel6"])).hexdigest()
    return obs, digest


def test_every_block_arrives_in_order_and_fast_runs_are_deterministic(tmp_path: Path) -> None:
    first, digest1 = run_jog(tmp_path, "a")
    for topic in ("drive", "sensors", "accel6"):
        blocks = first.blocks[topic]
        assert blocks, topic
        assert _contiguous(blocks), f"{topic}: ticks not contiguous"
    assert first.ticks("drive") == first.ticks("sensors") == first.ticks("accel6")
    emulated_s = sum(b[1] for b in first.blocks["drive"]) / m.TICK_RATE_HZ
    assert emulated_s >= JOG_S
    accel = np.concatenate([np.frombuffer(b[2]).reshape(-1, 6) for b in first.blocks["accel6"]])
    assert np.abs(accel).max() > 0, "the sine on leg 2 moved the platform"
    second, digest2 = run_jog(tmp_path, "b")
    assert first.ticks("accel6") == second.ticks("accel6")
    assert digest1 == digest2, "fast pacing must be deterministic to the byte"
