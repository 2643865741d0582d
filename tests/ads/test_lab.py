"""pyads (the real Beckhoff ADS library) against a lab with its ADS server: the paper's
Table 5 through ADS alone gives `microvib run paper-table5 --pace fast`'s results to the
last digit; ReadState follows the runtime; cycle-count notifications arrive at >= 10 Hz
during a run; wrong-state commands get their ADS codes from the real controller; a client
whose AMS Net ID is not allow-listed is refused.

pyads' library always connects to AMS/TCP port 48898, so the lab's ADS server listens there
(the tests are skipped when another process holds it). The fixture's lab ends every process
it started by pid.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.master_ui.shell.net import free_port, unique_rig_key
from microvib.proto import messages as m
from microvib.proto.transport import send_command
from tests.conftest import REPO

pyads = pytest.importorskip("pyads")
pytestmark = pytest.mark.integration
ADS_PORT = 48898
EXAMPLE = REPO / "examples" / "ads_paper_table5.py"


def _port_taken(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    if _port_taken(ADS_PORT):
        pytest.skip(f"AMS/TCP port {ADS_PORT} is in use by another process")
    logs = tmp_path_factory.mktemp("ads-lab-logs")
    opts = LabOptions(port=free_port(), rig_key=unique_rig_key("ads"), pace="fast",
                      log_dir=logs, services=("plant", "daq", "controller", "ads"),
                      ads_port=ADS_PORT)
    with Lab(opts) as running:
        yield running


@pytest.fixture(scope="module")
def plc(lab: Lab) -> Iterator[object]:
    conn = pyads.Connection("127.0.0.1.1.1", pyads.PORT_TC3PLC1, "127.0.0.1")
    conn.open()
    yield conn
    conn.close()


def _table(stdout: str) -> list[tuple[str, float, float, float, str]]:
    """(axis, freq_hz, actual, error_pct, status) rows the example printed."""
    rows = []
    for line in stdout.splitlines():
        cells = line.split()
        if len(cells) == 7 and cells[0] in m.AXES:
            rows.append((cells[0], float(cells[1]), float(cells[3]), float(cells[5]),
                         cells[6].lower()))
    return rows


def test_table5_through_ads_alone_equals_microvib_run(lab: Lab, tmp_path: Path) -> None:
    # first on the fresh lab: fast pacing is deterministic from a lab's start
    ads = subprocess.run([sys.executable, str(EXAMPLE)], capture_output=True, text=True,
                         timeout=600)
    assert ads.returncode == 0, ads.stdout + ads.stderr
    got = _table(ads.stdout)
    assert len(got) == 18  # 3 lines x 6 axes
    env = {k: v for k, v in os.environ.items() if k != "MICROVIB_DAQ_RECORDINGS_DIR"}
    ref = subprocess.run([sys.executable, "-m", "microvib", "run", "paper-table5", "--pace",
                          "fast", "--json", "results.json", "--quiet"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr
    want = [(r["axis"], r["freq_hz"], r["actual"], r["error_pct"], r["status"])
            for r in json.loads((tmp_path / "results.json").read_text())["lines"]]
    assert got == want  # every float to the last digit (printed with repr)


def test_read_state_and_device_info(plc: object) -> None:
    name, _version = plc.read_device_info()  # type: ignore[attr-defined]
    assert name == "microvib PLC"
    assert plc.read_state()[0] == pyads.ADSSTATE_RUN  # type: ignore[attr-defined]
    assert plc.read_by_name("GVL_State.sRuntime") == "RUN"  # type: ignore[attr-defined]
    assert plc.read_by_name("GVL_State.nAdsState") == pyads.ADSSTATE_RUN  # type: ignore[attr-defined]
    # the FRF identified for Table 5, as an array
    n = plc.read_by_name("GVL_Frf.nFreqs")  # type: ignore[attr-defined]
    assert plc.read_by_name("GVL_Frf.nCount") >= 1 and 3 <= n <= 256  # type: ignore[attr-defined]
    h_re = plc.read_by_name("GVL_Frf.aRe", pyads.PLCTYPE_LREAL * (256 * 36))  # type: ignore[attr-defined]
    assert any(v != 0.0 for v in h_re[: n * 36]) and not any(h_re[n * 36:])


def _refused(plc: object, bit: str) -> int:
    with pytest.raises(pyads.ADSError) as exc:
        plc.write_by_name(f"GVL_Cmd.{bit}", True, pyads.PLCTYPE_BOOL)  # type: ignore[attr-defined]
    assert plc.read_by_name(f"GVL_Cmd.{bit}") is False  # type: ignore[attr-defined]
    return int(exc.value.err_code)


def test_wrong_state_and_bad_tests_are_refused_by_the_controller(plc: object) -> None:
    p = plc
    seq = p.read_by_name("GVL_State.sSequencer")  # type: ignore[attr-defined]
    assert seq in ("DONE", "IDLE", "READY")
    assert _refused(p, "bStop") == 0x712  # nothing to stop
    assert _refused(p, "bAbort") == 0x712  # nothing to abort
    # a test outside the rig's band: the controller names spec.lines.0.freq_hz
    p.write_by_name("GVL_Cmd.sPreset", "", pyads.PLCTYPE_STRING)  # type: ignore[attr-defined]
    p.write_list_by_name({"GVL_Cmd.nLines": 1, "GVL_Cmd.sName": "too-high"})  # type: ignore[attr-defined]
    p.write_by_name("GVL_Cmd.aFreq_Hz", [4900.0] + [0.0] * 15, pyads.PLCTYPE_LREAL * 16)  # type: ignore[attr-defined]
    p.write_by_name("GVL_Cmd.aTarget", [1.0] + [0.0] * 95, pyads.PLCTYPE_LREAL * 96)  # type: ignore[attr-defined]
    assert _refused(p, "bLoad") == 0x706
    assert "outside the rig's band" in p.read_by_name("GVL_Cmd.sLastCmdError")  # type: ignore[attr-defined]
    assert p.read_by_name("GVL_State.sSequencer") == seq  # type: ignore[attr-defined]  # nothing moved


def test_cycle_count_notifications_and_leg_forces_during_a_run(lab: Lab, plc: object) -> None:
    stamps: list[float] = []
    lock = threading.Lock()

    def on_note(notification: object, name: str) -> None:
        with lock:
            stamps.append(time.perf_counter())

    attr = pyads.NotificationAttrib(4, trans_mode=pyads.ADSTRANS_SERVERONCHA)
    handles = plc.add_device_notification("GVL_Task.nCycleCount", attr, on_note)  # type: ignore[attr-defined]
    forces = plc.read_by_name("GVL_Io.aLegForce_N", pyads.PLCTYPE_LREAL * 6)  # type: ignore[attr-defined]  # starts the drive subscription
    assert lab.link is not None
    try:
        reply = send_command(lab.link, m.Jog(leg=1, freq_hz=20.0,
                                             amplitude_n=2.0, duration_s=120.0))
        assert reply.ok, reply.error
        t0 = time.perf_counter()
        assert _refused(plc, "bIdentify") == 0x712  # the sequencer is JOGGING
        peak = 0.0
        while time.perf_counter() - t0 < 60:
            seq = plc.read_by_name("GVL_State.sSequencer")  # type: ignore[attr-defined]
            forces = plc.read_by_name("GVL_Io.aLegForce_N", pyads.PLCTYPE_LREAL * 6)  # type: ignore[attr-defined]
            peak = max(peak, abs(forces[0]))
            if seq != "JOGGING":
                break
            time.sleep(0.02)
        t1 = time.perf_counter()
    finally:
        plc.del_device_notification(*handles)  # type: ignore[attr-defined]
    with lock:
        rate_hz = len([s for s in stamps if t0 <= s <= t1]) / (t1 - t0)
    print(f"cycle-count notifications: {rate_hz:.1f} Hz over {t1 - t0:.1f} s; "
          f"leg 1 peak force seen {peak:.3f} N")
    assert t1 - t0 > 1.0
    assert rate_hz >= 10.0
    assert 0.1 < peak <= 2.0 + 1e-9  # the jog's sine on leg 1, read through ADS


STRANGER = """
import sys, pyads
pyads.set_local_address("10.9.8.7.1.1")
plc = pyads.Connection("127.0.0.1.1.1", 851, "127.0.0.1")
plc.open()
plc.set_timeout(2000)
try:
    plc.read_state()
except pyads.ADSError as exc:
    print("refused", exc.err_code)
    sys.exit(0)
print("served")
sys.exit(1)
"""


def test_a_client_with_a_net_id_outside_the_allow_list_is_refused(plc: object) -> None:
    p = subprocess.run([sys.executable, "-c", STRANGER], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "refused" in p.stdout
    assert plc.read_state()[0] == pyads.ADSSTATE_RUN  # type: ignore[attr-defined]  # still serving
