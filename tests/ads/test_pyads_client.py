"""Beckhoff's ADS library (through pyads) against the server in this process, fed by a fake
controller: names, handles, sum commands, the symbol upload, cyclic and on-change
notifications. (pyads connects to port 48898 only: skipped when it is taken.)"""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest

from microvib.ads.shell.settings import AccessPolicy, AdsSettings
from tests.ads.helpers import Running, running_server, status

pyads = pytest.importorskip("pyads")


@pytest.fixture(scope="module")
def served() -> Iterator[tuple[Running, object]]:
    with socket.socket() as s:
        if s.connect_ex(("127.0.0.1", 48898)) == 0:
            pytest.skip("AMS/TCP port 48898 is in use by another process")
    with running_server(port=48898) as r:
        plc = pyads.Connection("127.0.0.1.1.1", 851, "127.0.0.1")
        plc.open()
        try:
            yield r, plc
        finally:
            plc.close()


def test_names_handles_and_sum_commands(served: tuple[Running, object]) -> None:
    _, plc = served
    assert plc.read_by_name("GVL_State.sIo") == "OP"  # type: ignore[attr-defined]  # type from the server
    errors = plc.write_list_by_name({"GVL_Cmd.nLines": 2, "GVL_Cmd.fRamp_s": 1.5,  # type: ignore[attr-defined]
                                     "GVL_Cmd.sName": "two"})
    assert set(errors.values()) == {"no error"}
    got = plc.read_list_by_name(["GVL_Cmd.nLines", "GVL_Cmd.fRamp_s", "GVL_Cmd.sName"])  # type: ignore[attr-defined]
    assert got == {"GVL_Cmd.nLines": 2, "GVL_Cmd.fRamp_s": 1.5, "GVL_Cmd.sName": "two"}
    handle = plc.get_handle("GVL_Cmd.fDwell_s")  # type: ignore[attr-defined]
    plc.write_by_name("", 4.25, pyads.PLCTYPE_LREAL, handle=handle)  # type: ignore[attr-defined]
    assert plc.read_by_name("", pyads.PLCTYPE_LREAL, handle=handle) == 4.25  # type: ignore[attr-defined]
    plc.release_handle(handle)  # type: ignore[attr-defined]
    names = {s.name for s in plc.get_all_symbols()}  # type: ignore[attr-defined]
    assert {"GVL_Cmd.bStart", "GVL_Result.aActual", "GVL_Frf.aRe"} <= names


def test_a_preset_loads_through_a_rising_edge(served: tuple[Running, object]) -> None:
    r, plc = served
    plc.write_by_name("GVL_Cmd.sPreset", "paper-table5", pyads.PLCTYPE_STRING)  # type: ignore[attr-defined]
    plc.write_by_name("GVL_Cmd.bLoad", True, pyads.PLCTYPE_BOOL)  # type: ignore[attr-defined]
    plc.write_by_name("GVL_Cmd.bLoad", False, pyads.PLCTYPE_BOOL)  # type: ignore[attr-defined]
    assert plc.read_by_name("GVL_Test.sName") == "table5"  # type: ignore[attr-defined]
    assert plc.read_by_name("GVL_Test.nLines") == 3  # type: ignore[attr-defined]
    assert r.controller.loaded


def test_cyclic_and_on_change_notifications(served: tuple[Running, object]) -> None:
    r, plc = served
    lock = threading.Condition()
    seen: dict[str, list[int]] = {"cyclic": [], "change": []}

    def collect(kind: str) -> object:
        def cb(notification: object, name: str) -> None:
            _, _, value = plc.parse_notification(notification, pyads.PLCTYPE_UDINT)  # type: ignore[attr-defined]
            with lock:
                seen[kind].append(value)
                lock.notify_all()
        return cb

    def arrived(kind: str, value: int) -> bool:
        with lock:  # bounded: a loaded host delays, it does not lose an on-change value
            return lock.wait_for(lambda: value in seen[kind], timeout=10.0)

    cyclic = plc.add_device_notification(  # type: ignore[attr-defined]
        "GVL_Task.nCycleCount", pyads.NotificationAttrib(
            4, trans_mode=pyads.ADSTRANS_SERVERCYCLE, cycle_time=50), collect("cyclic"))
    change = plc.add_device_notification(  # type: ignore[attr-defined]
        "GVL_Task.nCycleCount", pyads.NotificationAttrib(4), collect("change"))
    try:
        assert arrived("change", 0)  # the first value at once
        for i in range(1, 11):  # each change is sent before the next is made
            r.feed_status(status(cycles=i))
            assert arrived("change", i)
        n_cyclic = len(seen["cyclic"])
        assert arrived("cyclic", 10)  # cyclic goes on, changed or not
        with lock:
            lock.wait_for(lambda: len(seen["cyclic"]) >= n_cyclic + 3, timeout=10.0)
    finally:
        plc.del_device_notification(*cyclic)  # type: ignore[attr-defined]
        plc.del_device_notification(*change)  # type: ignore[attr-defined]
    with lock:
        assert seen["change"] == list(range(11))  # the first value, then every change
        assert len(seen["cyclic"]) >= n_cyclic + 3 and seen["cyclic"][-1] == 10


def test_access_policy_and_settings() -> None:
    policy = AccessPolicy(["127.0.0.1.1.1"], ["127.0.0.1/32", "10.0.0.0/8"])
    assert policy.host_ok("127.0.0.1") and policy.host_ok("10.1.2.3")
    assert not policy.host_ok("192.168.1.1") and not policy.host_ok("nonsense")
    assert policy.host_ok("::ffff:127.0.0.1")  # an IPv4 peer on a dual-stack socket
    assert policy.net_id_ok(bytes([127, 0, 0, 1, 1, 1]))
    assert not policy.net_id_ok(bytes([10, 0, 0, 1, 1, 1]))
    assert AccessPolicy(["*"], []).net_id_ok(bytes(6))
    with pytest.raises(ValueError, match="AMS Net ID"):
        AdsSettings(allowed_net_ids=["1.2.3"])
    with pytest.raises(ValueError):
        AdsSettings(allowed_hosts=["not-an-address"])
    assert AdsSettings().host == "127.0.0.1" and AdsSettings().port == 48898
