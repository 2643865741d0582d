"""The sweep in headless Chromium: the test editor's sine-sweep mode (presets into it,
field errors from the server beside the fields, nothing sent; a sweep typed in, saved as
a profile and loaded), then the sweep run from the page's buttons, its profile drawn in
the Sweep panel. The tests run in file order on one lab.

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
from microvib.proto.sweepspec import SweepSpec, load_any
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


SW = "#sweep-editor "


def _collected(page) -> SweepSpec:  # type: ignore[no-untyped-def]
    """The editor's sweep as the server's model reads it (numbers typed as text)."""
    return SweepSpec.model_validate(page.evaluate("MVEditor.collect()"))


def _apply(page, preset: str, row: int = 0) -> None:  # type: ignore[no-untyped-def]
    page.select_option("#preset", preset)
    if row:
        page.select_option("#preset-row", str(row))
    page.click("#btn-apply-preset")


def _sent(page) -> int:  # type: ignore[no-untyped-def]
    return int(page.evaluate("fetch('/api/state').then(r => r.json())"
                             ".then(d => d.status.ui.commands_sent)"))


def test_the_sweep_presets_load_into_the_sweep_editor(page) -> None:  # type: ignore[no-untyped-def]
    page.wait_for_function("!document.getElementById('btn-load').disabled", timeout=60_000)
    _apply(page, "preset:sweep-5-300-log", 1)
    assert page.input_value("#editor-mode") == "sweep"
    assert page.is_visible("#sweep-editor") and not page.is_visible("#spec-fields")
    assert not page.is_visible("#multi-editor") and not page.is_visible("#single-editor")
    assert page.input_value("#f-name") == "sweep-y"
    assert page.input_value(SW + '[data-field="profile.0.axis"]') == "y"
    assert page.input_value(SW + '[data-field="profile.0.breakpoints"]') == "5:1"
    assert page.input_value("#sweep-rate-kind") == "rate_oct_min"
    assert page.input_value("#sweep-rate") == "2"
    assert _collected(page) == load_any("sweep-5-300-log")[1]
    _apply(page, "preset:sweep-6axis")
    assert page.locator("#sweep-profile tbody tr").count() == 6
    assert _collected(page) == load_any("sweep-6axis")[0]
    # a line test back in the editor: the line editor again, the sweep's fields hidden
    _apply(page, "preset:paper-table5")
    assert page.input_value("#editor-mode") == "multi" and not page.is_visible("#sweep-editor")
    assert page.evaluate("MVEditor.collect()").get("mode") is None
    # a fresh sweep from a line test: the editor's defaults are the model's
    page.select_option("#editor-mode", "sweep")
    fresh = SweepSpec(mode="sweep", name="table5", start_hz=5.0, end_hz=300.0,
                      rate_oct_min=2.0, profile=[{"axis": "x", "breakpoints": [
                          {"freq_hz": 5.0, "amp": 1.0}]}])  # type: ignore[list-item]
    got = _collected(page).model_dump()
    assert got == {**fresh.model_dump(), "name": got["name"], "description": got["description"]}
    assert page.errors == []  # type: ignore[attr-defined]


def test_sweep_field_errors_show_beside_the_fields_and_nothing_is_sent(page) -> None:  # type: ignore[no-untyped-def]
    _apply(page, "preset:sweep-6axis")
    faults = {"compression": "2", "sweeps": "0", "profile.1.breakpoints": "5:0",
              "notching.leg_force_n": "20:x"}
    for field, value in faults.items():
        page.fill(SW + f'[data-field="{field}"]', value)
    before = _sent(page)
    page.click("#btn-load")
    page.wait_for_function("document.getElementById('editor-message').textContent"
                           ".startsWith('not sent: 4 problem(s)')", timeout=10_000)
    text = {f: page.text_content(SW + f'[data-err-for="{f}"]') or "" for f in faults}
    assert "less than or equal to 1" in text["compression"], text
    assert "greater than or equal to 1" in text["sweeps"], text
    assert text["profile.1.breakpoints"].startswith("0.amp: Input should be greater than 0")
    assert text["notching.leg_force_n"].startswith("0.amp: Input should be a valid number")
    for field in faults:
        assert "invalid" in (page.get_attribute(SW + f'[data-field="{field}"]', "class") or "")
    # a rule of the whole sweep, once the fields are valid: beside the field it names
    page.fill(SW + '[data-field="compression"]', "0.5")
    page.fill(SW + '[data-field="sweeps"]', "1")
    page.fill(SW + '[data-field="profile.1.breakpoints"]', "5:1")
    page.fill(SW + '[data-field="notching.leg_force_n"]', "")
    page.fill(SW + '[data-field="end_hz"]', "4")
    page.click("#btn-validate")
    err = page.locator(SW + '[data-err-for="end_hz"]')
    err.wait_for(state="visible", timeout=10_000)
    assert "must be above start_hz (5.0 Hz)" in (err.text_content() or "")
    # the rig's band: 400 Hz is beyond the paper rig's
    page.fill(SW + '[data-field="end_hz"]', "400")
    page.click("#btn-validate")
    page.wait_for_function("document.querySelector('#sweep-editor [data-err-for=\"end_hz\"]')"
                           ".textContent.includes(\"outside the rig's band\")", timeout=10_000)
    assert _sent(page) == before
    assert page.errors == []  # type: ignore[attr-defined]


def test_a_sweep_typed_in_the_editor_saves_and_loads(page) -> None:  # type: ignore[no-untyped-def]
    """SPEC typed field by field (rows removed and added, a response limit added), saved
    as a profile, applied back from the saved list, loaded: the controller holds SPEC."""
    _apply(page, "preset:sweep-6axis")
    page.fill("#f-name", "ui-sweep")
    page.fill("#f-description", "")
    for field, value in {"start_hz": "20", "end_hz": "40", "settle_s": "0.5"}.items():
        page.fill(SW + f'[data-field="{field}"]', value)
    page.fill("#sweep-rate", "12")
    for _ in range(5):
        page.click("#sweep-profile tbody tr:first-child button")
    assert page.locator("#sweep-profile tbody tr").count() == 1
    page.select_option(SW + '[data-field="profile.0.axis"]', "y")
    page.fill(SW + '[data-field="profile.0.breakpoints"]', "20:1")
    page.fill(SW + '[data-field="notching.leg_force_n"]', "20:40")
    page.click("#btn-add-response")
    page.fill(SW + '[data-field="notching.response.0.channel"]', "rx")
    page.fill(SW + '[data-field="notching.response.0.limit"]', "20:100")
    want = SweepSpec.model_validate(SPEC)
    assert _collected(page) == want
    page.click("#btn-save-profile")
    page.wait_for_function("document.getElementById('editor-message').textContent"
                           ".startsWith('profile ui-sweep saved')", timeout=10_000)
    _apply(page, "preset:paper-table5")
    _apply(page, "profile:ui-sweep")
    assert page.input_value("#editor-mode") == "sweep" and _collected(page) == want
    page.click("#btn-load")
    page.wait_for_function("document.getElementById('cmd-message').textContent"
                           ".startsWith('load: ok')", timeout=30_000)
    loaded = page.evaluate("fetch('/api/state').then(r => r.json()).then(d => d.loaded_spec)")
    assert SweepSpec.model_validate_json(loaded) == want
    page.wait_for_function("document.getElementById('draft-state').textContent"
                           " === 'editor = loaded test'", timeout=10_000)
    assert page.errors == []  # type: ignore[attr-defined]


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
