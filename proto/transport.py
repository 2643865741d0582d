"""Zenoh sessions and typed endpoints, configured in one place.

Every process opens its session as a `Link(link_settings, service)` (`client_config`):
explicit endpoints, multicast and gossip scouting off (other Zenoh processes on the machine
must never be discovered), connect retry, a ~1 s lease, credentials when given, and a
liveliness token `microvib/<rig>/alive/<service>`. Receivers decode through
`Link.subscribe`, which counts and logs every payload that is not a valid message and never
lets one escape as a crash.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from microvib.proto import credentials as cr
from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.keys import Keys
from microvib.proto.settings import LinkSettings

log = logging.getLogger("microvib.transport")

# The lab's router config (its ACL), which direct peers apply to their own links too.
ROUTER_CONFIG = Path(__file__).resolve().parent.parent / "config" / "router.json5"
ROUTER_CONFIG_ENV = "MICROVIB_ROUTER_CONFIG"


def router_config_file() -> Path:
    """The router config in use: $MICROVIB_ROUTER_CONFIG, else the lab's."""
    return Path(os.environ.get(ROUTER_CONFIG_ENV, ROUTER_CONFIG))


def _insert(conf: zenoh.Config, key: str, value: Any) -> None:
    conf.insert_json5(key, json.dumps(value))


def base_config(mode: str, lease_ms: int = 1000) -> zenoh.Config:
    """Settings common to routers and clients: no scouting of any kind, short lease."""
    conf = zenoh.Config()
    _insert(conf, "mode", mode)
    _insert(conf, "scouting/multicast/enabled", False)
    _insert(conf, "scouting/gossip/enabled", False)
    _insert(conf, "transport/link/tx/lease", lease_ms)
    _insert(conf, "transport/link/tx/keep_alive", 4)
    return conf


def client_config(link: LinkSettings) -> zenoh.Config:
    """The zenoh.Config of a service process connecting to the lab's router."""
    conf = base_config(link.mode, link.lease_ms)
    _insert(conf, "connect/endpoints", link.connect)
    _insert(conf, "connect/timeout_ms", int(link.open_timeout_s * 1000))
    _insert(conf, "connect/exit_on_failure", True)
    _insert(conf, "connect/retry", {"period_init_ms": 100, "period_max_ms": 1000,
                                    "period_increase_factor": 2})
    if link.peer_acl:
        _insert(conf, "listen/endpoints", link.listen)
        _insert(conf, "access_control", peer_access_control(link.peer_acl))
    elif link.mode == "peer":
        # A peer must listen somewhere; an ephemeral loopback port keeps it private.
        _insert(conf, "listen/endpoints", ["tcp/127.0.0.1:0"])
    creds = link.credentials()
    if creds:
        user, password = creds
        _insert(conf, "transport/auth/usrpwd", {"user": user, "password": password})
    if link.tls_root_ca:
        # The router's certificate must chain to the lab CA and name the host connected to;
        # with a certificate of its own the node authenticates too (mutual TLS).
        tls: dict[str, Any] = {"root_ca_certificate": link.tls_root_ca,
                               "verify_name_on_connect": True}
        if link.tls_cert:
            tls |= {"enable_mtls": True, "connect_certificate": link.tls_cert,
                    "connect_private_key": link.tls_key}
            if link.listen:  # a direct peer shows the same certificate to those it accepts
                tls |= {"listen_certificate": link.tls_cert,
                        "listen_private_key": link.tls_key}
        _insert(conf, "transport/link/tls", tls)
    return conf


# Everything a Zenoh ACL rule can name: what the router forwards has passed its own ACL.
_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]


def by_certificate(acl: dict[str, Any]) -> dict[str, Any]:
    """An access_control whose subjects name each role by its certificate's CN instead of
    its user name (the rules and policies unchanged)."""
    subjects = [{"id": s["id"], "cert_common_names": [cr.cert_common_name(u)
                                                       for u in s.get("usernames", [])]}
                for s in acl.get("subjects", [])]
    return {**acl, "subjects": subjects}


def peer_access_control(config_file: str | Path) -> dict[str, Any]:
    """The router config's access_control, for a peer that guards its own direct links.

    The rules and policies stay the router's, the roles named by their certificates: on a
    link this peer opened, only the certificate says who accepted it. The router, named by
    its certificate too, may pass anything: its own ACL has filtered what it forwards.
    """
    acl = by_certificate(json.loads(
        zenoh.Config.from_file(str(config_file)).get_json("access_control")))
    router = cr.ROUTER_USER
    return {**acl,
            "rules": [*acl.get("rules", []),
                      {"id": "from-router", "permission": "allow",
                       "flows": ["ingress", "egress"], "messages": _ALL_MESSAGES,
                       "key_exprs": ["microvib/**"]}],
            "subjects": [*acl["subjects"], {"id": router,
                                            "cert_common_names": [cr.cert_common_name(router)]}],
            "policies": [*acl.get("policies", []),
                         {"id": router, "subjects": [router], "rules": ["from-router"]}]}


class Link:
    """An open session for one service, with its keys and liveliness token."""

    def __init__(self, link: LinkSettings, service: str, announce: bool = True) -> None:
        self.settings = link
        self.service = service
        self.keys = Keys(link.rig)
        self.session = zenoh.open(client_config(link))
        self.decode_errors: Counter[str] = Counter()
        self._token: Any = None
        # in_order samples, in arrival order, for one handler thread (`subscribe`)
        self._ordered: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._ordered_thread: threading.Thread | None = None
        if announce:
            self.announce()

    def announce(self) -> None:
        """Declare the liveliness token: others take this process as present and ready.

        A service that must set up first (subscriptions, a plant description) opens its Link
        with announce=False and calls this when it is ready; declarations on one session
        reach the router in order, so peers see its subscriptions before its token."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.service))

    def publisher(self, key: str, *, express: bool = True) -> zenoh.Publisher:
        """A reliable publisher: BLOCK congestion control, so no block is ever dropped.

        Express (no batching) by default: measured here, batching holds a 12 kB block for
        about 5 ms per hop, against 0.3 ms express; the control loop is latency-bound (a
        credit window of a few blocks), and nothing in microvib publishes small messages at
        a rate where batching would pay.
        """
        return self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK, express=express)

    def subscribe(self, key: str, codec: Codec[Any], handler: Callable[[Any], None], *,
                  in_order: bool = False) -> zenoh.Subscriber[None]:
        """Subscribe with decoding; invalid payloads are counted under `key` and logged.

        in_order: the handlers of all `in_order` subscriptions of this link run on one
        thread of its own, fed in the order the samples arrived (one publisher's messages
        on several keys stay in the order it put them). Zenoh's receiving thread only
        queues them: a handler that takes long (the DAQ creating a recording's HDF5 file,
        1.2 s on a loaded host) run there had stopped the link's keep-alives for longer than
        the 1 s lease, and the router dropped the DAQ ("daq lost" 80 ms into the next run:
        the chaos suite). Such a handler must still not wait for anything that another
        `in_order` handler of the link has yet to handle."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = codec.decode(sample.payload.to_bytes())
            except ProtoError as exc:
                self.count_error(key, exc)
                return
            try:
                handler(msg)
            except Exception:  # a handler bug must not kill the zenoh callback thread
                log.exception("%s: handler for %s failed", self.service, key)
                self.decode_errors[f"{key}#handler"] += 1

        if in_order:
            return self.session.declare_subscriber(key, self._queued(on_sample))
        return self.session.declare_subscriber(key, on_sample)

    def watch_presence(self, key: str, handler: Callable[[zenoh.Sample], None], *,
                       in_order: bool = False) -> zenoh.Subscriber[None]:
        """Follow the liveliness tokens under `key` (with their history).

        in_order: the handler runs on the link's in-order thread, after every `in_order`
        sample that arrived before the token's change. A peer's last messages then come
        before the news that it is gone: the DAQ had taken a controller that stopped
        right after its run's stop document for lost, and closed that run's recording as
        a fault, when the document still waited in the queue."""
        def on_change(sample: zenoh.Sample) -> None:
            try:
                handler(sample)
            except Exception:  # a handler bug must not kill the thread that calls it
                log.exception("%s: presence handler for %s failed", self.service, key)

        return self.session.liveliness().declare_subscriber(
            key, self._queued(on_change) if in_order else on_change, history=True)

    def _queued(self, call: Callable[[zenoh.Sample], None]
                ) -> zenoh.handlers.Callback[zenoh.Sample]:
        """A Zenoh callback that only queues `call` for the link's in-order thread."""
        if self._ordered_thread is None:
            self._ordered_thread = threading.Thread(
                target=self._run_ordered, name=f"{self.service}-in-order", daemon=True)
            self._ordered_thread.start()

        def queue(sample: zenoh.Sample) -> None:
            self._ordered.put(lambda: call(sample))

        return zenoh.handlers.Callback(queue, indirect=False)

    def _run_ordered(self) -> None:
        while (work := self._ordered.get()) is not None:
            work()

    def count_error(self, key: str, exc: Exception) -> None:
        self.decode_errors[key] += 1
        n = self.decode_errors[key]
        if n <= 10 or n % 1000 == 0:  # log the first few, then every thousandth
            log.warning("%s: invalid payload on %s (%d so far): %s", self.service, key, n, exc)

    def alive_services(self, timeout_s: float = 1.0) -> set[str]:
        """Names of the services whose liveliness tokens are present now."""
        found = set()
        for reply in self.session.liveliness().get(self.keys.alive_all, timeout=timeout_s):
            if reply.ok is not None:
                found.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return found

    def close(self) -> None:
        try:
            if self._token is not None:
                self._token.undeclare()
        finally:
            self.session.close()
            self._ordered.put(None)  # the in-order thread ends after what is queued

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def query(session: zenoh.Session, key: str, payload: bytes, timeout_s: float = 5.0) -> bytes:
    """One query, the first OK reply's bytes; TimeoutError when nobody answered."""
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
        err = reply.err
        raise ConnectionError(
            f"{key}: error reply: {err.payload.to_bytes() if err is not None else b''!r}")
    raise TimeoutError(f"{key}: no reply within {timeout_s} s (is the service running?)")


def plant_info_reply(session: zenoh.Session, key: str, timeout_s: float,
                     plant_session: str = "") -> tuple[bytes, str]:
    """(payload, replier's session id) of one plant/info reply; with `plant_session`, of
    that plant only (while a swapped plant and its successor both answer, every reply is
    asked for). TimeoutError when none (of it) answered."""
    if not plant_session:
        for reply in session.get(key, timeout=timeout_s):
            if reply.ok is None:
                err = reply.err
                raise ConnectionError(
                    f"{key}: error reply: {err.payload.to_bytes() if err is not None else b''!r}")
            rid = reply.replier_id
            return reply.ok.payload.to_bytes(), str(rid.zid) if rid is not None else ""
        raise TimeoutError(f"{key}: no reply within {timeout_s} s (is the plant running?)")
    for reply in session.get(key, timeout=timeout_s, target=zenoh.QueryTarget.ALL,
                             consolidation=zenoh.ConsolidationMode.NONE):
        rid = reply.replier_id
        if reply.ok is not None and rid is not None and str(rid.zid) == plant_session:
            return reply.ok.payload.to_bytes(), plant_session
    raise TimeoutError(f"{key}: no reply from plant session {plant_session} within "
                       f"{timeout_s} s")


def fetch_plant_info(link: Link, timeout_s: float, stop: threading.Event | None = None,
                     retry_s: float = 0.25, plant_session: str = "") -> m.PlantInfo:
    """Query plant/info until a valid PlantInfo arrives; TimeoutError after timeout_s (or
    when `stop` is set first). Invalid replies are counted under the key like any other bad
    payload; a plant at another tick rate than this build's is an invalid reply too."""
    return fetch_plant_info_from(link, timeout_s, stop, retry_s, plant_session)[0]


def fetch_plant_info_from(link: Link, timeout_s: float, stop: threading.Event | None = None,
                          retry_s: float = 0.25, plant_session: str = ""
                          ) -> tuple[m.PlantInfo, str]:
    """fetch_plant_info, and the session id of the plant that answered ("" if unknown);
    with `plant_session`, that plant's description only."""
    key = link.keys.plant_info
    codec = Codec(m.PlantInfo)
    deadline = time.monotonic() + timeout_s
    attempts = 0
    last = "no reply"
    while time.monotonic() < deadline and not (stop is not None and stop.is_set()):
        attempts += 1
        try:
            remaining = max(0.1, min(2.0, deadline - time.monotonic()))
            payload, replier = plant_info_reply(link.session, key, remaining, plant_session)
            info = codec.decode(payload)
            if info.tick_rate_hz != m.TICK_RATE_HZ:
                raise ProtoError(f"tick_rate_hz {info.tick_rate_hz}, this build runs at "
                                 f"{m.TICK_RATE_HZ}")
            return info, replier
        except ProtoError as exc:
            link.count_error(key, exc)
            last = f"invalid reply: {exc}"
        except (TimeoutError, ConnectionError) as exc:
            last = str(exc)
        if attempts == 1 or attempts % 20 == 0:
            log.info("%s: waiting for the plant on %s (%s)", link.service, key, last)
        if stop is not None:
            stop.wait(retry_s)
        else:
            time.sleep(retry_s)
    waited = timeout_s - max(0.0, deadline - time.monotonic())
    if stop is not None and stop.is_set():
        raise TimeoutError(f"{key}: stopped after {waited:.3g} s without a valid plant "
                           f"description ({last})")
    raise TimeoutError(f"{key}: no valid plant description within {timeout_s:g} s ({last})")


class LatestValue:
    """Thread-safe holder of the most recent message of a topic (for status views)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: Any = None
        self.updated = threading.Event()

    def set(self, value: Any) -> None:
        with self._lock:
            self._value = value
        self.updated.set()

    def get(self) -> Any:
        with self._lock:
            return self._value


def send_command(link: Link, cmd: Any, timeout_s: float = 10.0) -> Any:
    """Send one controller command and return its decoded CmdReply.

    Raises TimeoutError when no controller answered, ProtoError when the reply is invalid.
    """
    from microvib.proto.codec import codec_for

    raw = query(link.session, link.keys.controller_cmd, codec_for(m.Command).encode(cmd),
                timeout_s)
    return codec_for(m.CmdReply).decode(raw)
