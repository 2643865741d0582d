from microvib.master_ui.core.progress import ProgressView, phase_label, render


def test_bar_fills_with_progress_and_names_the_phase():
    line = render(ProgressView(3, 18, "table3-x-5hz", "IDENTIFYING", "", 0.5, 12.3), width=10)
    assert line.startswith("[ 3/18] table3-x-5hz  identification")
    assert "[#####.....]" in line and " 50%" in line and "t=12.30 s" in line


def test_phase_label_prefers_the_controllers_phase():
    assert phase_label("RUNNING", "dwell") == "dwell"
    assert phase_label("RAMP_UP", "") == "ramp up"
    assert phase_label("RUNNING", "") == "dwell"


def test_progress_is_clipped():
    assert "[####]" in render(ProgressView(1, 1, "t", "RUNNING", "", 7.0, 0.0), width=4)
