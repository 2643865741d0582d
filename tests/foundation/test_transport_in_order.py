"""In-order handlers run off Zenoh's receiving thread: a slow one keeps the link alive."""

from __future__ import annotations

import threading

import zenoh

from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.settings import link_settings
from microvib.proto.transport import Link
from tests.conftest import wait_for

HOLD_S = 2.5  # the first handler call takes this long: over twice the 1 s lease


def test_a_slow_in_order_handler_keeps_the_link_and_the_order(router: str,
                                                             rig_name: str) -> None:
    """The DAQ creates a recording's file in its run-document handler (1.2 s on a loaded
    host): run on Zenoh's receiving thread, that stopped the link's keep-alives, the
    router dropped the DAQ after its 1 s lease and the controller faulted "daq lost"."""
    seen: list[tuple[str, int]] = []
    released = threading.Event()
    lost: list[str] = []
    with Link(link_settings("controller", rig_name, [router]), "controller") as ctl, \
            Link(link_settings("daq", rig_name, [router]), "daq") as daq:
        codec = Codec(m.Event)

        def handler(key: str):
            def on(msg: m.Event) -> None:
                if not seen:
                    released.wait(HOLD_S)  # the slow first call
                seen.append((key, msg.k))
            return on

        keys = [ctl.keys.events("controller"), ctl.keys.controller_run]
        for key in keys:
            daq.subscribe(key, codec, handler(key), in_order=True)

        def on_token(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                lost.append(str(sample.key_expr))

        watch = ctl.session.liveliness().declare_subscriber(ctl.keys.alive("daq"), on_token)
        pubs = [ctl.publisher(key) for key in keys]
        wait_for(lambda: all(p.matching_status.matching for p in pubs), 10, "subscriptions")
        sent = []
        for k in range(40):
            key = keys[k % 2]
            pubs[k % 2].put(codec.encode(m.Event(k=k, source="controller", kind="probe",
                                                 severity="info", message="")))
            sent.append((key, k))
        wait_for(lambda: len(seen) == len(sent), 10 + HOLD_S, "every sample handled")
        watch.undeclare()
        assert seen == sent
        assert not lost, "the slow handler's link was dropped"
        assert "daq" in ctl.alive_services()


def test_a_peer_gone_is_handled_after_its_last_in_order_messages(router: str,
                                                                  rig_name: str) -> None:
    """The DAQ closed a run's recording as a fault ("controller lost") when the controller
    stopped right after its stop document, which still waited on the in-order thread."""
    order: list[str] = []
    handling, released = threading.Event(), threading.Event()
    with Link(link_settings("daq", rig_name, [router]), "daq") as daq:
        codec = Codec(m.Event)

        def on_stop(msg: m.Event) -> None:
            handling.set()
            released.wait(HOLD_S)  # still handling the stop document when the peer leaves
            order.append("stop")

        def on_presence(sample: zenoh.Sample) -> None:
            order.append("gone" if sample.kind == zenoh.SampleKind.DELETE else "here")

        daq.subscribe(daq.keys.controller_run, codec, on_stop, in_order=True)
        daq.watch_presence(daq.keys.alive("controller"), on_presence, in_order=True)
        with Link(link_settings("controller", rig_name, [router]), "controller") as ctl:
            wait_for(lambda: order == ["here"], 10, "the controller's token")
            pub = ctl.publisher(ctl.keys.controller_run)
            wait_for(lambda: pub.matching_status.matching, 10, "the subscription")
            pub.put(codec.encode(m.Event(k=1, source="controller", kind="stop",
                                         severity="info", message="")))
            wait_for(handling.is_set, 10, "the stop document")
        wait_for(lambda: len(order) == 3, 10 + HOLD_S, "the stop and the token's end")
        assert order == ["here", "stop", "gone"]
