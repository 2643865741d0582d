"""Issue 6 acceptance in headless Chromium: the lab in fast pacing, the page drives it.

Needs Debian's chromium (`apt-get install -y chromium`); skipped with the reason otherwise.
"""

from __future__ import annotations

import io
import json
import re
import shutil
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.master_ui.shell.net import free_port, unique_rig_key

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = [
    pytest.mark.browser, pytest.mark.integration,
    pytest.mark.skipif(not Path(CHROMIUM).exists(),
                       reason=f"{CHROMIUM} missing: apt-get install -y chromium"),
]


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Lab, str]]:
    tmp = tmp_path_factory.mktemp("browser-lab")
    opts = LabOptions(port=free_port(), rig_key=unique_rig_key("ui"), pace="fast",
                      ui_port=free_port(), log_dir=tmp / "logs",
                      recordings_dir=str(tmp / "runs"), start_timeout_s=60.0)
    with Lab(opts) as running:
        yield running, f"http://127.0.0.1:{opts.ui_port}"
    shutil.rmtree(tmp / "runs", ignore_errors=True)  # identification files are large


@pytest.fixture(scope="module")
def page(lab: tuple[Lab, str]):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(lab[1] + "/")
        pg.errors = errors  # type: ignore[attr-defined]
        yield pg
        browser.close()


def _api_state(base: str) -> dict:
    with urllib.request.urlopen(base + "/api/state", timeout=5) as r:
        return json.load(r)


def _sent(base: str) -> tuple[int, int]:
    """(commands the UI sent, commands the controller counted)."""
    st = _api_state(base)["status"]
    return st["ui"]["commands_sent"], st["controller"]["counters"]["commands"]


def _curve_pixels(png: bytes) -> tuple[int, int]:
    """Pixels of the time plot's curve colour (#1f4e79) and how many rows they span."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    curve = (np.abs(img - [0x1F, 0x4E, 0x79]).sum(axis=2) < 60)
    return int(curve.sum()), int(curve.any(axis=1).sum())


def test_table5_from_the_page(page, lab) -> None:
    page.wait_for_function("!document.getElementById('btn-identify').disabled",
                           timeout=60_000)
    page.select_option("#preset", "paper-table5")
    page.click("#btn-apply-preset")
    page.click("#btn-load")
    page.wait_for_function("document.getElementById('cmd-message').textContent"
                           ".startsWith('load: ok')", timeout=10_000)
    page.click("#btn-identify")
    page.wait_for_function("document.getElementById('seq-state').textContent === 'READY'",
                           timeout=120_000)
    page.click("#btn-start")
    page.wait_for_function("document.getElementById('seq-state').textContent === 'DONE'",
                           timeout=120_000)
    page.wait_for_function(
        "document.querySelectorAll('#results-table tbody tr').length === 18", timeout=10_000)
    rows = page.eval_on_selector_all(
        "#results-table tbody tr", "rs => rs.map(r => [...r.cells].map(c => c.textContent))")
    assert len(rows) == 18
    errors = [abs(float(r[6])) for r in rows]
    assert max(errors) <= 1.0, rows
    assert all(r[8] == "PASS" for r in rows)
    assert {r[1] for r in rows} == {"x", "y", "z", "rx", "ry", "rz"}
    # the live plot shows the dwell: curves in every panel, not a blank canvas
    page.wait_for_function("document.getElementById('live-info').textContent"
                           ".startsWith('last dwell')", timeout=10_000)
    n_pixels, n_rows = _curve_pixels(page.locator("#time-plot").screenshot())
    assert n_pixels > 3000 and n_rows > 200, (n_pixels, n_rows)
    assert page.errors == []  # type: ignore[attr-defined]


def test_the_rig_panel_shows_the_plants_modes(page, lab) -> None:
    page.wait_for_function("document.getElementById('rig-table').textContent"
                           ".includes('modes')", timeout=30_000)
    text = page.text_content("#rig-table") or ""
    found = re.findall(r"(\d+\.\d+) Hz \((\w+)\)", text.split("modes", 1)[1])
    assert [d for _, d in found] == ["x", "y", "rz", "z", "rx", "ry"], text  # Table 1's order
    assert abs(float(found[0][0]) / 1.6473 - 1) < 0.01  # the as-built rig (with spread)


def test_history_offers_the_recording_and_the_report(page, lab) -> None:
    """After the table5 run: its row in the history links the recording and the report
    (the same self-contained HTML `microvib report` writes)."""
    page.wait_for_function("document.querySelectorAll('#history-table tbody tr').length >= 2",
                           timeout=10_000)
    # The DAQ closes the file after the run's last blocks are in: the row links it once the
    # recording_closed event has refreshed the history.
    page.wait_for_function(
        "[...document.querySelectorAll('#history-table tbody tr')].some(r =>"
        " r.textContent.includes('test') && r.querySelectorAll('a[download]').length === 2)",
        timeout=30_000)
    test_row = page.locator("#history-table tbody tr", has_text="test").first
    assert test_row.locator("a[download]").count() == 2
    with page.expect_download(timeout=60_000) as dl:
        test_row.locator("a", has_text="report").click()
    html = Path(dl.value.path()).read_text()
    assert html.count("data:image/png") == 3 and html.count("<td class=l>table5</td>") >= 18
    with page.expect_download(timeout=60_000) as dl:
        test_row.locator("a[href^='/api/recordings/']").click()
    assert Path(dl.value.path()).read_bytes()[:8] == b"\x89HDF\r\n\x1a\n"


@pytest.mark.parametrize("field, value, expected", [
    ("lines.0.freq_hz", "0", "greater than 0"),
    ("lines.1.x_mg", "abc", "valid number"),
    ("lines.2.rz_mrad_s2", "200000", "predicted peak force"),
])
def test_invalid_input_shows_the_message_and_sends_nothing(page, lab, field, value,
                                                           expected) -> None:
    base = lab[1]
    page.wait_for_function("!document.getElementById('btn-load').disabled", timeout=60_000)
    page.select_option("#preset", "paper-table5")
    page.click("#btn-apply-preset")
    before = _sent(base)
    page.fill(f'[data-field="{field}"]', value)
    page.click("#btn-load")
    err = page.locator(f'[data-err-for="{field}"]')
    err.wait_for(state="visible", timeout=10_000)
    assert expected in err.text_content()
    assert "invalid" in (page.get_attribute(f'[data-field="{field}"]', "class") or "")
    assert _sent(base) == before  # (Identify and Start never send the editor's draft)


def test_single_line_editor_validates_on_the_server(page, lab) -> None:
    base = lab[1]
    page.wait_for_function("!document.getElementById('btn-load').disabled", timeout=60_000)
    page.select_option("#editor-mode", "single")
    page.select_option("#single-axis", "3")  # rx
    assert page.text_content("#single-unit") == "mrad/s²"
    before = _sent(base)
    page.fill("#single-freq", "0")
    page.fill("#single-amp", "100")
    page.click("#btn-load")
    err = page.locator('[data-err-for="lines.0.freq_hz"]')
    err.wait_for(state="visible", timeout=10_000)
    assert "greater than 0" in err.text_content()
    assert _sent(base) == before
    page.fill("#single-freq", "40")
    page.click("#btn-load")
    page.wait_for_function("document.getElementById('cmd-message').textContent"
                           ".startsWith('load: ok')", timeout=10_000)
    # table5's FRF has lines at 20, 150 and 300 Hz: the page says 40 Hz is not measured
    assert "FRF not measured at 40.000 Hz (interpolated)" in page.text_content("#cmd-message")
    assert page.is_visible("#btn-identify-first")  # and offers to identify first
    assert _sent(base)[0] == before[0] + 1
    loaded = json.loads(_api_state(base)["loaded_spec"])
    assert loaded["lines"] == [{**loaded["lines"][0], "freq_hz": 40.0, "rx_mrad_s2": 100.0}]
    assert loaded["lines"][0]["x_mg"] == 0.0
