"""The transport floor: what one Zenoh hop costs here, with the lab's own router, ACL and
credentials, and no microvib work at all.

A publisher process (role controller, key plant/drive) sends 12 kB payloads at the fast
pipeline's block rate to a subscriber process (role plant) through the embedded router;
each process's CPU time (all its threads, Zenoh's included) is divided by the messages.
One fast-pacing block needs 3 puts (drive, sensors, accel6) and 4 deliveries (drive to
the plant and the DAQ, sensors to the DAQ, accel6 to the controller), hence

    transport_floor_us_per_block = 3 * pub + 4 * (router + sub)

and, were both cores busy with nothing else, at most
    transport_floor_rtf_b250 = 2 cores / floor / (20 blocks per emulated s at B = 250).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from microvib.bench_pipeline import _free_port
from microvib.master_ui.shell.lab import Lab, LabOptions

PAYLOAD_BYTES = 12_000  # a 250-tick drive or accel6 block: 250 x 6 x 8 bytes
RATE_PER_S = 2000.0     # RTF 100 at B = 250
CORES = 2


def _cpu_s(pid: int | None = None) -> float:
    if pid is None:
        t = os.times()
        return t.user + t.system
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _worker(role: str, endpoint: str, rig: str, n: int) -> None:
    """One side of the hop, in its own process: prints 'ready', then its CPU as JSON."""
    from microvib.proto.settings import link_settings
    from microvib.proto.transport import Link

    link = Link(link_settings(role, rig, [endpoint]), role)
    got = [0]
    if role == "plant":
        def on_sample(sample: object) -> None:
            sample.payload.to_bytes()  # type: ignore[attr-defined]  # as the services do
            got[0] += 1

        link.session.declare_subscriber(link.keys.drive, on_sample)
        print("ready", flush=True)
        sys.stdin.readline()
        t0 = _cpu_s()
        sys.stdin.readline()
        print(json.dumps({"cpu_s": _cpu_s() - t0, "n": got[0]}), flush=True)
        return
    pub = link.publisher(link.keys.drive)
    deadline = time.monotonic() + 10
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    print("ready", flush=True)
    sys.stdin.readline()
    payload, t0, w0 = os.urandom(PAYLOAD_BYTES), _cpu_s(), time.perf_counter()
    for i in range(n):
        pub.put(payload)
        pause = w0 + (i + 1) / RATE_PER_S - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
    print(json.dumps({"cpu_s": _cpu_s() - t0, "wall_s": time.perf_counter() - w0}),
          flush=True)


def _spawn(role: str, endpoint: str, rig: str, n: int) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-m", "microvib.bench_transport", role, endpoint,
                          rig, str(n)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    assert p.stdout is not None
    if p.stdout.readline().strip() != "ready":
        p.kill()
        raise RuntimeError(f"transport bench: the {role} side did not start")
    return p


def _say(p: subprocess.Popen[str]) -> None:
    assert p.stdin is not None
    p.stdin.write("\n")
    p.stdin.flush()


def run_bench(quick: bool = False) -> dict[str, float]:
    n = 4000 if quick else 20000
    with tempfile.TemporaryDirectory() as tmp:
        opts = LabOptions(port=_free_port(), rig_key="benchhop", services=(),
                          ui_port=_free_port(), log_dir=Path(tmp) / "logs",
                          operator_session=False)
        with Lab(opts) as lab:
            router_pid = lab.children["router"].pid
            sub = _spawn("plant", opts.endpoint, opts.rig_key, n)
            pub = _spawn("controller", opts.endpoint, opts.rig_key, n)
            try:
                r0 = _cpu_s(router_pid)
                _say(sub)
                _say(pub)
                assert pub.stdout is not None and sub.stdout is not None
                sent = json.loads(pub.stdout.readline())
                time.sleep(0.2)  # the last messages arrive
                router_s = _cpu_s(router_pid) - r0
                _say(sub)
                received = json.loads(sub.stdout.readline())
            finally:
                for p in (pub, sub):
                    p.kill()
                    p.wait()
    us = {side: 1e6 * s / n for side, s in (("pub", sent["cpu_s"]), ("router", router_s),
                                            ("sub", received["cpu_s"]))}
    floor = 3 * us["pub"] + 4 * (us["router"] + us["sub"])
    return {
        "transport_us_per_msg_pub": us["pub"],
        "transport_us_per_msg_router": us["router"],
        "transport_us_per_msg_sub": us["sub"],
        "transport_lost_msgs": float(n - received["n"]),
        "transport_floor_us_per_block": floor,
        "transport_floor_rtf_b250": CORES * 1e6 / floor / 20.0,
    }


if __name__ == "__main__":
    _worker(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]))
