"""Issue 14, finding 6 (the smaller ones outside the UI): the router/lab port check, one
reading of MICROVIB_PRODUCTION everywhere, and the watchdog budget of a rig file."""

from __future__ import annotations

import socket
import tomllib

import pytest

from microvib.plant_sim.core.rig import RigError, rig_from_dict
from microvib.plant_sim.rig_file import PAPER_RIG
from microvib.proto import credentials as cr
from microvib.proto.settings import LinkSettings
from microvib.router import check_port_free


def test_a_port_in_time_wait_after_a_lab_stopped_is_free():
    # Before: the check bound without SO_REUSEADDR and called the port busy for 60 s.
    with socket.socket() as srv:
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        port = srv.getsockname()[1]
        cli = socket.create_connection(("127.0.0.1", port))
        conn, _ = srv.accept()
        conn.close()  # the listening side closes first: its port goes to TIME_WAIT
        cli.recv(1)
        cli.close()
    check_port_free(f"tcp/127.0.0.1:{port}")  # no OSError
    with socket.socket() as busy:  # a real listener still makes it busy
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        with pytest.raises(OSError, match="busy"):
            check_port_free(f"tcp/127.0.0.1:{busy.getsockname()[1]}")


@pytest.mark.parametrize("raw", ["y", "Y", "yes", "1", "true", "on", "t", "n", "no", "0",
                                 "false", "off", "f"])
def test_the_lab_and_router_read_production_as_the_services_do(raw):
    # Before: "y" (and "t") was production for the services (pydantic's bool) but not for
    # the lab and the router.
    env = {cr.PRODUCTION_ENV: raw}
    service = LinkSettings.model_validate({"production": raw}).production
    assert cr.production_requested(False, env) is service


def test_an_unreadable_production_value_is_an_error():
    with pytest.raises(cr.CredentialsError, match="MICROVIB_PRODUCTION"):
        cr.production_requested(False, {cr.PRODUCTION_ENV: "maybe"})


def _paper() -> dict:
    return tomllib.loads(PAPER_RIG.read_text())


@pytest.mark.parametrize("watchdog_s, ramp_s, ok", [
    (0.05, 0.045, True), (0.1, 0.0001, False), (10.0, 0.045, False), (0.06, 0.05, False),
    (0.02, 0.08, True)])
def test_rig_check_holds_the_watchdog_to_the_100_ms_budget(watchdog_s, ramp_s, ok):
    # Before: watchdog_s up to 10 s passed `rig check`.
    data = _paper()
    data["actuator"]["watchdog_s"], data["actuator"]["ramp_down_s"] = watchdog_s, ramp_s
    if ok:
        rig_from_dict(data)
        return
    with pytest.raises(RigError) as err:
        rig_from_dict(data)
    assert "watchdog_s" in str(err.value) or "0.1" in str(err.value)
