"""The transport floor: what one Zenoh hop costs here, with the lab's own router, ACL and
credentials, and no microvib work at all; and what the levers against it would save.

A publisher process (role controller, key plant/drive) sends payloads to subscriber
processes (role plant); each process's CPU time (all its threads, Zenoh's included) is
divided by the messages. One fast-pacing block needs 3 puts (drive, sensors, accel6) and 4
deliveries (drive to the plant and the DAQ, sensors to the DAQ, accel6 to the controller).

Variants (key suffix), each measured in the same bench run:
- "" (the lab as it is): 12 kB messages through the embedded router at the fast pipeline's
  2000 per second (RTF 100 at B = 250), every side with the default transport (Zenoh moves
  payloads over 3 kB into shared memory on one host);
- `_burst`: the same messages back to back (what a pipeline that queues them pays);
- `_48kb`: a sensor block's size (12 channels, applied forces and truth);
- `_peer`: a direct peer link, no router: the subscriber listens, carrying the router's
  ACL and user/password dictionary itself (so it guards its own input), the publisher
  connects to it with its credentials;
- `_peer2`: the same with two subscribers (the drive goes to the plant and the DAQ): what
  one put to two direct peers costs the publisher;
- `_peer_noshm`: the direct link with shared memory switched off on both sides.

    transport_floor_us_per_block = 3 pub + 4 (router + sub)                (via the router)
    transport_floor_us_per_block_peer = pub_peer2 + 2 pub_peer + 4 sub_peer (direct links)

and, were both cores busy with nothing else, at most
    transport_floor_rtf_b250[_peer] = 2 cores / floor / (20 blocks per emulated s at B = 250).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from microvib.bench_pipeline import _cpu_s, _free_port
from microvib.master_ui.shell.lab import Lab, LabOptions

PAYLOAD_BYTES = 12_000  # a 250-tick drive or accel6 block: 250 x 6 x 8 bytes
SENSOR_BYTES = 48_000  # a 250-tick sensor block: 12 channels, applied forces, truth
RATE_PER_S = 2000.0     # RTF 100 at B = 250
CORES = 2


@dataclass(frozen=True)
class Variant:
    suffix: str
    peer: bool = False  # a direct link (no router)
    subscribers: int = 1
    paced: bool = True  # at RATE_PER_S, else back to back
    payload_bytes: int = PAYLOAD_BYTES
    shm: bool = True


VARIANTS = (Variant(""), Variant("_burst", paced=False),
            Variant("_48kb", payload_bytes=SENSOR_BYTES),
            Variant("_peer", peer=True), Variant("_peer2", peer=True, subscribers=2),
            Variant("_peer_burst", peer=True, paced=False),
            Variant("_peer_noshm", peer=True, shm=False))


def _peer_listener_config(endpoint: str, shm: bool) -> zenoh.Config:
    """A subscriber that others connect to directly: the router's ACL and dictionary on a
    peer session listening on `endpoint`."""
    from microvib.router import DEFAULT_CONFIG, router_config

    conf = router_config(DEFAULT_CONFIG, endpoint)
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(shm))
    return conf


def _worker(role: str, endpoints: str, rig: str, n: int, opts: str) -> None:
    """One side of the hop, in its own process: prints 'ready', then its CPU as JSON."""
    from microvib.proto.keys import Keys
    from microvib.proto.settings import link_settings
    from microvib.proto.transport import client_config

    o = json.loads(opts)
    key = Keys(rig).drive
    got = [0]
    if role == "plant":
        conf = _peer_listener_config(endpoints, o["shm"]) if o["peer"] else \
            client_config(link_settings(role, rig, [endpoints]))
        session = zenoh.open(conf)

        def on_sample(sample: object) -> None:
            sample.payload.to_bytes()  # type: ignore[attr-defined]  # as the services do
            got[0] += 1

        session.declare_subscriber(key, on_sample)
        print("ready", flush=True)
        sys.stdin.readline()
        t0 = _cpu_s()
        sys.stdin.readline()
        print(json.dumps({"cpu_s": _cpu_s() - t0, "n": got[0]}), flush=True)
        return
    # a peer connects to every subscriber it is given (a client only to the first)
    settings = link_settings(role, rig, endpoints.split(","),
                             mode="peer" if o["peer"] else "client")
    conf = client_config(settings)
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(o["shm"]))
    session = zenoh.open(conf)
    pub = session.declare_publisher(key,
                                    congestion_control=zenoh.CongestionControl.BLOCK,
                                    express=True)  # as Link.publisher
    deadline = time.monotonic() + 10
    # zenoh's stub types matching_status as bool; it is a MatchingStatus (.matching)
    while (not pub.matching_status.matching  # type: ignore[attr-defined]
           and time.monotonic() < deadline):
        time.sleep(0.01)
    time.sleep(0.2)  # every subscriber's declaration in (matching needs only one)
    print("ready", flush=True)
    sys.stdin.readline()
    payload, t0, w0 = os.urandom(o["payload_bytes"]), _cpu_s(), time.perf_counter()
    for i in range(n):
        pub.put(payload)
        if o["paced"]:
            pause = w0 + (i + 1) / RATE_PER_S - time.perf_counter()
            if pause > 0:
                time.sleep(pause)
    print(json.dumps({"cpu_s": _cpu_s() - t0, "wall_s": time.perf_counter() - w0}),
          flush=True)


def _spawn(role: str, endpoints: str, rig: str, n: int, v: Variant) -> subprocess.Popen[str]:
    opts = json.dumps({"peer": v.peer, "paced": v.paced, "payload_bytes": v.payload_bytes,
                       "shm": v.shm})
    p = subprocess.Popen([sys.executable, "-m", "microvib.bench_transport", role, endpoints,
                          rig, str(n), opts], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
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


def _measure(v: Variant, n: int, router_endpoint: str, router_pid: int, rig: str
             ) -> dict[str, float]:
    """Per-message CPU, us, of the publisher, the router (0 on a direct link) and a
    subscriber (their mean), and the messages a subscriber missed."""
    ends = [f"tcp/127.0.0.1:{_free_port()}" for _ in range(v.subscribers)] if v.peer \
        else [router_endpoint] * v.subscribers
    procs: list[subprocess.Popen[str]] = []
    try:
        subs = [_spawn("plant", e, rig, n, v) for e in ends]
        procs += subs
        pub = _spawn("controller", ",".join(dict.fromkeys(ends)), rig, n, v)
        procs.append(pub)
        r0 = _cpu_s(router_pid)
        for p in [*subs, pub]:
            _say(p)
        assert pub.stdout is not None
        sent = json.loads(pub.stdout.readline())
        time.sleep(0.2)  # the last messages arrive
        router_s = 0.0 if v.peer else _cpu_s(router_pid) - r0
        received = []
        for s in subs:
            _say(s)
            assert s.stdout is not None
            received.append(json.loads(s.stdout.readline()))
    finally:
        for p in procs:
            p.kill()
            p.wait()
    return {"pub": 1e6 * sent["cpu_s"] / n, "router": 1e6 * router_s / n / v.subscribers,
            "sub": 1e6 * sum(r["cpu_s"] for r in received) / n / len(received),
            "lost": float(sum(n - r["n"] for r in received))}


def run_bench(quick: bool = False, variants: tuple[Variant, ...] = VARIANTS
              ) -> dict[str, float]:
    n = 4000 if quick else 20000
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        opts = LabOptions(port=_free_port(), rig_key="benchhop", services=(),
                          ui_port=_free_port(), log_dir=Path(tmp) / "logs",
                          operator_session=False)
        with Lab(opts) as lab:
            router_pid = lab.children["router"].pid
            assert router_pid is not None
            for v in variants:
                us = _measure(v, n, opts.endpoint, router_pid, opts.rig_key)
                for side in ("pub", "router", "sub"):
                    out[f"transport_us_per_msg_{side}{v.suffix}"] = us[side]
                out[f"transport_lost_msgs{v.suffix}"] = us["lost"]
    out["transport_floor_us_per_block"] = floor = (
        3 * out["transport_us_per_msg_pub"]
        + 4 * (out["transport_us_per_msg_router"] + out["transport_us_per_msg_sub"]))
    out["transport_floor_rtf_b250"] = CORES * 1e6 / floor / 20.0
    if "transport_us_per_msg_pub_peer2" in out:
        out["transport_floor_us_per_block_peer"] = peer = (
            out["transport_us_per_msg_pub_peer2"] + 2 * out["transport_us_per_msg_pub_peer"]
            + 4 * out["transport_us_per_msg_sub_peer"])
        out["transport_floor_rtf_b250_peer"] = CORES * 1e6 / peer / 20.0
    return out


if __name__ == "__main__":
    _worker(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])
