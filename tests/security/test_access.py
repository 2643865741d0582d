"""Authentication and access control, enforced by a real router process over loopback.

Ordering is the synchronisation: zenoh delivers one session's messages in order through the
router, and a subscriber's and a queryable's callbacks run in the receiving session's order,
so when a session's query (a fence) reaches a queryable, every put that session made before
it has reached the same receiver too, if the router let it through. No sleeping.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
import zenoh

from microvib.proto import credentials as cr
from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from microvib.proto.keys import Keys
from microvib.proto.settings import LinkSettings, link_settings
from microvib.proto.transport import Link, client_config
from tests.conftest import Processes, wait_for

pytestmark = pytest.mark.integration
DRIVE = Codec(m.DriveBlock)
N_PUTS = 20  # valid drive blocks per intruder, and as many garbage payloads


def _session(role: str, rig: str, router: str, **kw: object) -> zenoh.Session:
    """A session as `role`, without a liveliness token (an intruder needs none)."""
    return zenoh.open(client_config(link_settings(role, rig, [router], **kw)))


@contextmanager
def _sessions(*roles: str, rig: str, router: str) -> Iterator[list[zenoh.Session]]:
    sessions = [_session(r, rig, router) for r in roles]
    try:
        yield sessions
    finally:
        for s in sessions:
            s.close()


def _blocks(epoch: int, n: int = N_PUTS) -> list[bytes]:
    force = pack(np.full((50, 6), 5.0))
    return [DRIVE.encode(m.DriveBlock(seq=i, epoch=epoch, k0=i * 50, n_ticks=50,
                                      force_n=force)) for i in range(n)]


def _publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that knows of a subscriber: zenoh drops a put in the sending session when
    it knows of none, so only after this does a refused put reach the router at all."""
    pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
    wait_for(lambda: pub.matching_status.matching, 10.0, f"a subscriber of {key} known")
    return pub


def _attack(session: zenoh.Session, keys: Keys, epoch: int) -> None:
    """Valid drive blocks and garbage on plant/drive."""
    pub = _publisher(session, keys.drive)
    for payload in _blocks(epoch):
        pub.put(payload)
    for i in range(N_PUTS):
        pub.put(bytes([i]) * 17)
    pub.undeclare()


def _drive(session: zenoh.Session, keys: Keys, payloads: list[bytes]) -> None:
    pub = _publisher(session, keys.drive)
    for payload in payloads:
        pub.put(payload)
    pub.undeclare()


def _fence(session: zenoh.Session, key: str, timeout_s: float = 10.0) -> bytes:
    replies = [r.ok.payload.to_bytes() for r in session.get(key, timeout=timeout_s)
               if r.ok is not None]
    assert replies, f"fence query on {key} got no reply"
    return replies[0]


# --- authentication -----------------------------------------------------------------------

@pytest.mark.parametrize("user,password", [("ui", "wrong"), ("controller", "dev-ui-not-secret"),
                                           ("intruder", "x"), ("", "")])
def test_wrong_or_missing_credentials_cannot_connect(router: str, rig_name: str, user: str,
                                                     password: str) -> None:
    link = LinkSettings(rig=rig_name, connect=[router], user=user, password=password,
                        open_timeout_s=1.0)
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(client_config(link))
    zenoh.open(client_config(link_settings("ui", rig_name, [router]))).close()  # control


# --- plant/drive ----------------------------------------------------------------------------

class DriveWatch:
    """A plant-role session: counts every sample on plant/drive and serves plant/info (the
    fence: its reply is sent after every earlier drive sample was counted)."""

    def __init__(self, rig: str, router: str) -> None:
        self.session = _session("plant", rig, router)
        self.keys = Keys(rig)
        self.lock = threading.Lock()
        self.count = 0
        self._sub = self.session.declare_subscriber(self.keys.drive, self._on_drive)
        self._q = self.session.declare_queryable(self.keys.plant_info, self._on_query)

    def _on_drive(self, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.count += 1

    def _on_query(self, query: zenoh.Query) -> None:
        with self.lock:
            n = self.count
        query.reply(self.keys.plant_info, str(n).encode())

    def close(self) -> None:
        self.session.close()


def test_only_the_controller_puts_reach_a_drive_subscriber(router: str, rig_name: str) -> None:
    keys = Keys(rig_name)
    watch = DriveWatch(rig_name, router)
    try:
        with _sessions("daq", "ui", "cli", "plant", "lab", "controller", rig=rig_name,
                       router=router) as (daq, ui, cli, plant, lab, ctl):
            # Each intruder that may ask for plant/info fences its own puts.
            for intruder in (daq, ui, cli):
                _attack(intruder, keys, epoch=666)
                assert _fence(intruder, keys.plant_info) == b"0"
            for intruder in (plant, lab):  # no query rights: the controller's fence follows
                _attack(intruder, keys, epoch=667)
            _drive(ctl, keys, _blocks(epoch=1, n=5))
            # The control: they do arrive (the subscriber and the queryable run on different
            # callback threads, so a fence alone could overtake the last of them).
            wait_for(lambda: watch.count >= 5, 10.0, "the controller's 5 drive blocks")
            assert _fence(ctl, keys.plant_info) == b"5"
            assert _fence(ui, keys.plant_info) == b"5"  # and nothing else came late
    finally:
        watch.close()


def test_unauthorised_drive_leaves_a_real_plant_untouched(procs: Processes, router: str,
                                                          rig_name: str) -> None:
    """A `microvib-plant` process: blocks_in, stale_dropped and decode_errors do not move
    for the ui, daq and cli users' drive blocks and garbage; the controller's count."""
    procs.start([sys.executable, "-m", "microvib.plant_sim"], "plant",
                env={"MICROVIB_CONNECT": router, "MICROVIB_RIG": rig_name,
                     **cr.role_env("plant")})
    keys = Keys(rig_name)
    status: list[m.PlantStatus] = []
    with Link(link_settings("ui", rig_name, [router]), "ui") as ui_link, \
            _sessions("daq", "cli", "controller", rig=rig_name, router=router) as (
                daq, cli, ctl):
        ui_link.subscribe(keys.plant_status, Codec(m.PlantStatus), status.append)
        wait_for(lambda: status, 60.0, f"plant status ({procs.log_text('plant')[-500:]})")
        before = status[-1]
        for intruder in (daq, cli, ui_link.session):
            _attack(intruder, keys, epoch=666)
            _fence(intruder, keys.plant_info)  # answered by the plant after those puts
        n = len(status)  # the ui's fence came last: statuses after it count everything
        wait_for(lambda: len(status) > n, 10.0, "a plant status after the fence")
        after = status[-1]
        assert (after.blocks_in, after.stale_dropped, after.decode_errors) == \
            (before.blocks_in, before.stale_dropped, before.decode_errors)
        assert before.blocks_in == 0 and not before.decode_errors
        _drive(ctl, keys, [*_blocks(epoch=1, n=3), b"garbage"])  # the control: these count
        wait_for(lambda: status[-1].blocks_in == 3, 10.0, "the controller's blocks counted")
        wait_for(lambda: status[-1].decode_errors.get(keys.drive) == 1, 10.0,
                 "the controller's garbage counted")


# --- controller/cmd -----------------------------------------------------------------------

def test_only_ui_and_cli_get_answers_from_controller_cmd(router: str, rig_name: str) -> None:
    keys = Keys(rig_name)
    seen: list[bytes] = []

    def on_query(query: zenoh.Query) -> None:
        seen.append(query.payload.to_bytes() if query.payload is not None else b"")
        query.reply(keys.controller_cmd, b"ok")

    refused = ("controller", "plant", "daq", "lab")
    with _sessions("controller", *refused, "ui", "cli", rig=rig_name, router=router) as (
            server, *sessions):
        q = server.declare_queryable(keys.controller_cmd, on_query)
        # Queriers that know of the queryable (zenoh skips a query nobody could answer): a
        # refused query reaches the router. A second controller session: a session's
        # queries to its own queryable never leave it.
        queriers = [s.declare_querier(keys.controller_cmd, timeout=1.5) for s in sessions]
        for querier in queriers:
            wait_for(lambda querier=querier: querier.matching_status.matching, 10.0,
                     "the queryable known")
        pending = [querier.get(payload=role.encode())  # all at once: the timeouts overlap
                   for role, querier in zip(refused, queriers, strict=False)]
        for role, replies in zip(refused, pending, strict=True):
            assert [r for r in replies if r.ok is not None] == [], role
        for role, querier in zip(("ui", "cli"), queriers[len(refused):], strict=True):
            replies = [r.ok.payload.to_bytes() for r in querier.get(payload=role.encode())
                       if r.ok is not None]
            assert replies == [b"ok"], role
        assert seen == [b"ui", b"cli"]  # the refused queries never reached it
        q.undeclare()


# --- liveliness -----------------------------------------------------------------------------

def test_a_role_cannot_pose_as_the_controller(router: str, rig_name: str) -> None:
    """The plant trusts the `alive/controller` token (its master is present): only the
    controller user may declare it."""
    keys = Keys(rig_name)
    with _sessions("daq", "ui", "cli", rig=rig_name, router=router) as intruders, \
            Link(link_settings("lab", rig_name, [router]), "lab") as lab:
        tokens = [s.liveliness().declare_token(keys.alive("controller")) for s in intruders]
        tokens.append(intruders[0].liveliness().declare_token(keys.alive("daq")))  # its own
        wait_for(lambda: "daq" in lab.alive_services(0.5), 10.0, "the daq's own token")
        assert lab.alive_services(0.5) == {"daq", "lab"}
        with Link(link_settings("controller", rig_name, [router]), "controller"):
            wait_for(lambda: "controller" in lab.alive_services(0.5), 10.0, "the controller")
        for t in tokens:
            t.undeclare()
