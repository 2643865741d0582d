"""The sweep's live view in headless Chromium: a sweep loaded through the UI's API, run
from the page's buttons, its profile drawn in the Sweep panel.

Needs Debian's chromium (`apt-get install -y chromium`); skipped with the reason otherwise.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.master_ui.shell.net import free_port, unique_rig_key
from tests.master_ui.test_browser import ARGS, CHROMIUM, _curve_pixels

pytestmark = [
    pytest.mark.browser, pytest.mark.integration,
    pytest.mark.skipif(not Path(CHROMIUM).exists(),
                       reason=f"{CHROMIUM} missing: apt-get install -y chromium"),
]

SPEC = {"mode": "sweep", "name": "ui-sweep", "start_hz": 20.0, "end_hz": 40.0,
        "rate_oct_min": 12.0, "settle_s": 0.5,
        "profile": [{"axis": "y", "breakpoints": [{"freq_hz": 20.0, "amp": 1.0}]}],
        # limit channels far above the motion: drawn beside the axis, nothing notched
        "notching": {"leg_force_n": [{"freq_hz": 20.0, "amp": 40.0}],
                     "response": [{"channel": "rx", "limit": [{"freq_hz": 20.0,
                                                                "amp": 100.0}]}]}}


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    sync_api = pytest.importorskip("playwright.sync_api")
    tmp = tmp_path_factory.mktemp("sweep-ui-lab")
    opts = LabOptions(port=free_port(), rig_key=unique_rig_key("ui"), pace="fast",
                      ui_port=free_port(), log_dir=tmp / "logs",
                      recordings_dir=str(tmp / "runs"), start_timeout_s=60.0)
    with Lab(opts), sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(f"{e}: {e.stack}"))
        pg.goto(f"http://127.0.0.1:{opts.ui_port}/")
        pg.errors = errors  # type: ignore[attr-defined]
        yield pg
        browser.close()
    shutil.rmtree(tmp / "runs", ignore_errors=True)


def test_a_sweep_from_the_page_draws_its_profile(page) -> None:  # type: ignore[no-untyped-def]
    page.wait_for_function("!document.getElementById('btn-identify').disabled",
                           timeout=60_000)
    reply = page.evaluate(
        "async spec => { const r = await fetch('/api/cmd/load', {method: 'POST', headers: "
        "{'Content-Type': 'application/json', 'X-Microvib-Station': "
        "sessionStorage.getItem('mv-station')}, body: JSON.stringify({spec})});"
        " return [r.status, await r.json()]; }", SPEC)
    assert reply[0] == 200 and reply[1]["ok"], json.dumps(reply)
    page.click("#btn-identify")
    page.wait_for_function("document.getElementById('seq-state').textContent === 'READY'",
                           timeout=240_000)  # a loaded 2-core host: the multisine's 48 s
    page.click("#btn-start")
    page.wait_for_function("document.getElementById('seq-state').textContent === 'DONE'",
                           timeout=240_000)
    page.wait_for_function("document.getElementById('sweep-info').textContent"
                           ".includes('ended success')", timeout=10_000)
    info = page.text_content("#sweep-info")
    assert "ui-sweep" in info and "0 notched" in info, info
    points = int(info.split("pass 1: ")[1].split(" points")[0])
    assert points > 30, info
    ratios = dict(x.split() for x in info.split("largest value / limit: ")[1].split(", "))
    assert sorted(ratios) == ["leg_force", "rx"] and all(0 < float(r) < 0.5
                                                         for r in ratios.values()), info
    png = page.locator("#sweep-plot").screenshot()
    # the measured amplitude and phase curves (#1f4e79): flat lines of 1.2 px on each panel
    n_pixels, n_rows = _curve_pixels(png)
    assert n_pixels > 100 and n_rows > 20, (n_pixels, n_rows)
    assert page.errors == []  # type: ignore[attr-defined]
