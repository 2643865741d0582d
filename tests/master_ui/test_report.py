import base64
import re

import numpy as np
import pytest

from microvib.master_ui import report_cli
from microvib.master_ui.core.spectra import amplitude_spectrum, plot_window, steady_segment
from microvib.master_ui.report import render_html
from microvib.master_ui.report_data import load_recording
from microvib.proto.runfile import RunFileError, find_run
from tests.master_ui.helpers import TABLE5, write_recording


def test_flattop_spectrum_reads_line_amplitudes():
    fs = 5000.0
    t = np.arange(10_000) / fs
    x = np.column_stack([2.0 * np.cos(2 * np.pi * 20 * t), 0.5 * np.sin(2 * np.pi * 150 * t)])
    f, amp = amplitude_spectrum(x, fs)
    assert amp[np.argmin(abs(f - 20)), 0] == pytest.approx(2.0, rel=2e-3)
    assert amp[np.argmin(abs(f - 150)), 1] == pytest.approx(0.5, rel=2e-3)


def test_segments():
    seg = steady_segment(30_000, 5000.0, 25_000, 2.0)
    assert (seg.start, seg.stop) == (15_000, 25_000)
    win = plot_window(seg, 5000.0, [20.0, 150.0])
    assert (win.start, win.stop) == (25_000 - 1250, 25_000)


def test_recording_loads_results_frf_and_dwell(tmp_path):
    rec = load_recording(write_recording(tmp_path / "r.h5", TABLE5))
    assert rec.test == "table5" and rec.exit_status == "success"
    assert len(rec.rows) == 18
    assert all(r.error_pct == pytest.approx(0.4) for r in rec.rows)
    assert rec.frf is not None and rec.frf.freqs_hz.tolist() == [20.0, 150.0, 300.0]
    assert rec.accel_si.shape == (10_000, 6)  # the dwell (2 s) before the results


def test_report_is_self_contained_with_every_row_and_figures(tmp_path):
    rec = load_recording(write_recording(tmp_path / "r.h5", TABLE5))
    html = render_html([rec], "t5")
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(images) == 3  # time domain, spectrum, FRF
    for b64 in images:
        assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n"
    assert not re.search(r"(src|href)=[\"'](https?:|//)", html)
    body = html.split("<h2>Results</h2>", 1)[1]
    assert body.count("<tr><td class=l>table5</td>") >= 18
    assert "0.1.0" in html and "&quot;freq_hz&quot;: 150.0" in html


def test_report_cli_by_uid_and_multi_run(tmp_path, capsys):
    one = TABLE5 | {"name": "one", "lines": TABLE5["lines"][:1]}
    write_recording(tmp_path / "a.h5", one, run_uid="aaaa1111")
    write_recording(tmp_path / "b.h5", TABLE5, run_uid="bbbb2222")
    out = tmp_path / "rep.html"
    code = report_cli.command("report", ["aaaa", "b.h5", "--recordings-dir", str(tmp_path),
                                         "-o", str(out)])
    assert code == 0
    html = out.read_text()
    assert "1. one" in html and "2. table5" in html and html.count("data:image/png") == 5
    assert "FRF: stepped, 1 line(s)" in html and "FRF: stepped, 3 line(s)" in html
    assert report_cli.command("report", ["nope", "--recordings-dir", str(tmp_path)]) == 2
    assert "nope: no run" in capsys.readouterr().err


def test_find_recording_refuses_ambiguous_prefix(tmp_path):
    write_recording(tmp_path / "a.h5", TABLE5, run_uid="abc1")
    write_recording(tmp_path / "b.h5", TABLE5, run_uid="abc2")
    with pytest.raises(RunFileError, match="2 runs"):
        find_run("abc", tmp_path)
    assert find_run("abc2", tmp_path).name == "b.h5"


def test_a_run_without_results_gets_a_row_saying_how_it_ended(tmp_path):
    from microvib.master_ui.report import RunData

    done = load_recording(write_recording(tmp_path / "r.h5", TABLE5))
    aborted = RunData(test="table3-x-5hz", exit_status="abort", reason="peak acceleration rx")
    html = render_html([done, aborted], "t")
    assert "<td colspan=8 class='l fail'>abort: peak acceleration rx</td>" in html
    assert "2. table3-x-5hz" in html and "No recorded samples" in html
