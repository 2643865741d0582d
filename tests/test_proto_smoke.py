"""The router fixture starts, and two links exchange a decoded message through it."""

import threading

import numpy as np

from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from microvib.proto.settings import link_settings
from microvib.proto.transport import Link


def test_two_links_exchange_through_router(router: str, rig_name: str) -> None:
    got: list[m.DriveBlock] = []
    done = threading.Event()
    with Link(link_settings("controller", rig_name, [router]), "controller") as a, \
            Link(link_settings("plant", rig_name, [router]), "plant") as b:
        codec = Codec(m.DriveBlock)

        def on_drive(msg: m.DriveBlock) -> None:
            got.append(msg)
            done.set()

        b.subscribe(a.keys.drive, codec, on_drive)
        pub = a.publisher(a.keys.drive)
        block = m.DriveBlock(seq=0, epoch=0, k0=0, n_ticks=2,
                             force_n=pack(np.ones((2, 6))))
        for _ in range(50):  # bounded: the subscription may take a moment to propagate
            pub.put(codec.encode(block))
            if done.wait(0.1):
                break
        pub.put(b"\x00garbage")
        assert got and got[0].k0 == 0
        assert "controller" in b.alive_services() and "plant" in a.alive_services()



def test_plant_info_model_arrays_are_size_checked() -> None:
    """A model matrix of the wrong size is refused at decode, naming the field."""
    import msgspec
    import pytest

    from microvib.proto import messages as m
    from microvib.proto.codec import Codec, ProtoError

    codec = Codec(m.PlantInfo)
    limits = m.LegLimits(peak_force_n=45.0, continuous_force_n=16.0, stroke_m=0.002,
                         max_speed_m_s=0.05)
    info = m.PlantInfo(rig="r", kind="k", tick_rate_hz=5000,
                       channels=[], limits=limits, jacobian=bytes(8 * 36),
                       band_hz=[5.0, 300.0], watchdog_s=0.1, model_k=bytes(8 * 35))
    with pytest.raises(ProtoError, match="model_k"):
        codec.decode(msgspec.msgpack.encode(info))
    ok = msgspec.structs.replace(info, model_k=bytes(8 * 36))
    assert codec.decode(codec.encode(ok)).model_k == ok.model_k
