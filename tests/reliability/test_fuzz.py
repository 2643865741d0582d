"""Fuzzing over loopback: 10,000+ invalid payloads on every subscribed key and hundreds of
malformed commands and plant/info queries, into a running lab (plant, DAQ, controller, UI).

Each payload is published by the role that owns the key (so the router's access control lets
it through, as it would a buggy or compromised owner). Nothing may crash, nothing may move
(sequencer state, emulated clock, plant and DAQ block counters, no drive or sensor block),
every payload is counted by every receiver in its status (ControllerStatus.counters
decode_errors:<key>, PlantStatus.decode_errors, DaqStatus.decode_errors, the UI's decode
errors in /api/state), and every malformed command gets an error reply naming `payload`.
"""

from __future__ import annotations

import json
import time
import urllib.request
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from microvib.proto import messages as m
from microvib.proto.codec import Codec
from tests.conftest import wait_for
from tests.reliability.fuzz import Fuzzer, samples
from tests.reliability.kit import jog, lab_options, raw_session, running_lab

pytestmark = pytest.mark.integration
N_PUT = 10_400
N_CMD = 600
N_INFO = 200
# key suffix -> (type decoded there, publishing role, receivers that count it)
TOPICS = {
    "plant/drive": (m.DriveBlock, "controller", ("plant", "daq")),
    "plant/sensors": (m.SensorBlock, "plant", ("daq",)),
    "daq/accel6": (m.Accel6Block, "daq", ("controller",)),
    "controller/run": (m.RunDoc, "controller", ("daq", "ui")),
    "controller/frf": (m.FrfMsg, "controller", ("daq", "ui")),
    "controller/results": (m.ResultsMsg, "controller", ("daq", "ui")),
    "controller/status": (m.ControllerStatus, "controller", ("ui",)),
    "controller/events": (m.Event, "controller", ("daq*", "ui")),
    "plant/events": (m.Event, "plant", ("daq*", "ui")),
    "daq/events": (m.Event, "daq", ("daq*", "ui", "controller")),
    "plant/status": (m.PlantStatus, "plant", ("controller", "ui")),
    "daq/status": (m.DaqStatus, "daq", ("ui",)),
    "daq/lines": (m.LinesMsg, "daq", ("ui",)),
    "daq/spectrum": (m.SpectrumMsg, "daq", ("ui",)),
    "daq/stream": (m.StreamMsg, "daq", ("ui",)),
}
# "daq*": the DAQ subscribes microvib/<rig>/*/events and counts under that key


def _ui_status(port: int) -> dict:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5) as r:
        return json.loads(r.read())["status"]


def _counts(obs, ui_port: int, root: str) -> dict[tuple[str, str], int]:
    """(receiver, key) -> decode errors it reports now."""
    out: dict[tuple[str, str], int] = {}
    st, ps, ds = obs.status(), obs.last("plant_status"), obs.last("daq_status")
    for name, n in st.counters.items():
        if name.startswith("decode_errors:"):
            out[("controller", name.split(":", 1)[1])] = n
    for key, n in ps.decode_errors.items():
        out[("plant", key)] = n
    for key, n in ds.decode_errors.items():
        out[("daq", key)] = n
    for key, n in _ui_status(ui_port)["ui"]["decode_errors"].items():
        out[("ui", key)] = n
    return out


def _expected(root: str, sent: Counter[str]) -> Counter[tuple[str, str]]:
    want: Counter[tuple[str, str]] = Counter()
    for suffix, n in sent.items():
        for receiver in TOPICS[suffix][2]:
            if receiver == "daq*":
                want[("daq", f"{root}/*/events")] += n
            else:
                want[(receiver, f"{root}/{suffix}")] += n
    return want


class Injectors:
    """One session per owning role, a BLOCK publisher (lossless, as the services') per key."""

    def __init__(self, lab) -> None:
        self.sessions = {role: raw_session(lab, role) for role in ("controller", "plant", "daq")}
        self.pubs = {suffix: self.sessions[role].declare_publisher(
            f"{lab.link.keys.root}/{suffix}", congestion_control=zenoh.CongestionControl.BLOCK)
            for suffix, (_, role, _) in TOPICS.items()}
        # A new session learns the subscribers from the router a moment after it opens and
        # until then drops its puts locally.
        wait_for(lambda: all(p.matching_status.matching for p in self.pubs.values()), 10,
                 "the publishers to match their subscribers")

    def warm_up(self, counts, want_keys) -> None:
        """An empty payload on every key until every receiver has counted one: the whole
        path (router, access control, subscriber) is live before anything is counted."""
        start = counts()

        def seen() -> bool:
            for pub in self.pubs.values():
                pub.put(b"")
            now = counts()
            return all(now.get(k, 0) > start.get(k, 0) for k in want_keys)
        wait_for(seen, 20, "the warm-up payloads counted", poll_s=0.3)

    def publish(self, sent: Counter[str]) -> dict[str, int]:
        valid = samples()
        everything = [msg for msgs in valid.values() for msg in msgs]
        fuzzers = {suffix: Fuzzer(t, valid[suffix], [x for x in everything
                                                     if x not in valid[suffix]], seed=i)
                   for i, (suffix, (t, _, _)) in enumerate(TOPICS.items())}
        names = list(TOPICS)
        for i in range(N_PUT):
            suffix = names[i % len(names)]
            self.pubs[suffix].put(fuzzers[suffix].invalid())
            sent[suffix] += 1
            if i % 500 == 499:
                time.sleep(0.05)  # let the receivers breathe: this is no load test
        kinds: Counter[str] = Counter()
        for f in fuzzers.values():
            kinds.update(f.kinds)
        return dict(kinds)

    def close(self) -> None:
        for s in self.sessions.values():
            s.close()


def _malformed_commands(lab) -> tuple[int, list[m.CmdReply]]:
    valid = samples()
    cmd_fuzz = Fuzzer(m.Command, valid["controller/cmd"],
                      [x for k, v in valid.items() if k != "controller/cmd" for x in v], 99)
    reply_codec = Codec(m.CmdReply)
    session = raw_session(lab, "cli")
    replies: list[m.CmdReply] = []
    info_ok = 0
    try:
        key = lab.link.keys.controller_cmd
        for batch in range(0, N_CMD, 50):
            handles = [session.get(key, payload=cmd_fuzz.invalid(), timeout=10.0)
                       for _ in range(min(50, N_CMD - batch))]
            for h in handles:
                got = [reply_codec.decode(r.ok.payload.to_bytes()) for r in h if r.ok]
                assert len(got) == 1, "one reply per command"
                replies.append(got[0])
        info_codec = Codec(m.PlantInfo)
        junk = Fuzzer(m.PlantInfo, [m.Reset()], [], 7)
        for _ in range(0, N_INFO, 50):
            handles = [session.get(lab.link.keys.plant_info, payload=junk.rng.bytes(
                int(junk.rng.integers(0, 300))), timeout=10.0) for _ in range(50)]
            for h in handles:
                info_ok += sum(1 for r in h if r.ok and info_codec.decode(r.ok.payload
                                                                          .to_bytes()))
    finally:
        session.close()
    return info_ok, replies


def test_fuzzing_every_key_and_queryable_changes_nothing_and_is_counted(tmp_path: Path) -> None:
    opts = lab_options(tmp_path, "fz", services=("plant", "daq", "controller", "ui"))
    with running_lab(opts) as (lab, obs):
        root = lab.link.keys.root
        obs.wait_op()
        wait_for(lambda: obs.last("plant_status") and obs.last("daq_status")
                 and _ui_status(opts.ui_port)["services"]["plant"], 30, "every status")
        time.sleep(0.5)  # the last blocks of the start-up (I/O to OP) come back
        st0 = obs.status()
        ps0, ds0 = obs.last("plant_status"), obs.last("daq_status")
        n_drive, n_sens, n_accel = (obs.count("drive"), obs.count("sensors"),
                                    obs.count("accel6"))
        sent: Counter[str] = Counter()
        inject = Injectors(lab)
        try:
            counts = lambda: _counts(obs, opts.ui_port, root)  # noqa: E731
            inject.warm_up(counts, list(_expected(root, Counter(dict.fromkeys(TOPICS, 1)))))
            time.sleep(0.5)  # the last status of each service carries every warm-up payload
            before = counts()
            t0 = time.monotonic()
            kinds = inject.publish(sent)
            info_ok, replies = _malformed_commands(lab)
        finally:
            inject.close()
        print(f"fuzz: {sum(sent.values())} payloads on {len(sent)} keys, {len(replies)} "
              f"commands, {N_INFO} plant/info queries in {time.monotonic() - t0:.1f} s; "
              f"kinds {kinds}")

        assert sum(sent.values()) >= 10_000 and set(sent) == set(TOPICS)
        assert all(not r.ok and r.field == "payload" and r.error for r in replies)
        assert len(replies) == N_CMD and info_ok == N_INFO
        want = _expected(root, sent)
        want[("controller", lab.link.keys.controller_cmd)] += N_CMD

        def counted() -> bool:
            now = _counts(obs, opts.ui_port, root)
            return all(now.get(k, 0) - before.get(k, 0) >= n for k, n in want.items())
        try:
            wait_for(counted, 30, "every payload counted in the statuses", poll_s=0.3)
        finally:
            now = _counts(obs, opts.ui_port, root)
            delta = {k: now.get(k, 0) - before.get(k, 0) for k in set(now) | set(before)}
            print("counted:", sorted((k, v, want.get(k, 0)) for k, v in delta.items()
                                     if v or want.get(k)))
        assert {k: v for k, v in delta.items() if v} == dict(want), "exactly these counts"

        # nothing moved: no block anywhere, clocks and states as before, all alive
        st, ps, ds = obs.status(), obs.last("plant_status"), obs.last("daq_status")
        assert (st.sequencer_state, st.io_state, st.k) == (st0.sequencer_state, "OP", st0.k)
        assert (ps.blocks_in, ps.k, ps.free_running, ps.stale_dropped) == \
            (ps0.blocks_in, ps0.k, False, ps0.stale_dropped)
        assert (ds.blocks_in, ds.recording) == (ds0.blocks_in, "")
        assert (obs.count("drive"), obs.count("sensors"), obs.count("accel6")) == \
            (n_drive, n_sens, n_accel)
        assert all(p.poll() is None for p in lab.children.values())
        # and the lab still works
        k = int(jog(lab, 0.2).data["k"])
        wait_for(lambda: obs.count("accel6") > n_accel and obs.last("accel6").k0 >= k + 900,
                 30, "a jog through the fuzzed lab")
