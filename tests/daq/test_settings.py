"""DAQ settings: TOML, environment, refusals that name the field; a plant that cannot span."""

from __future__ import annotations

from pathlib import Path

import pytest

from microvib.daq.core.reduction import SpanError
from microvib.daq.shell.service import DaqService
from microvib.daq.shell.settings import DaqSettings
from microvib.proto.settings import SettingsError, load_settings
from tests.daq.fakes import FakeLink
from tests.daq.helpers import plant_info, triax_channels


def test_toml_then_environment(tmp_path: Path) -> None:
    cfg = tmp_path / "daq.toml"
    cfg.write_text('recordings_dir = "/data/a"\n[recording]\nflush_interval_s = 0.2\n'
                   '[health]\nflat_ticks = 300\n[link]\nrig = "lab2"\n')
    s = load_settings(DaqSettings, cfg, "MICROVIB_DAQ_",
                      environ={"MICROVIB_DAQ_RECORDINGS_DIR": "/data/b",
                               "MICROVIB_DAQ_UI_RATE_HZ": "2.5"})
    assert (s.recordings_dir, s.ui_rate_hz, s.link.rig) == ("/data/b", 2.5, "lab2")
    assert s.recording.flush_interval_s == 0.2 and s.health.flat_ticks == 300


@pytest.mark.parametrize(("toml", "field"), [
    ("[recording]\nflush_interval_s = 2.0\n", "recording.flush_interval_s"),
    ("[health]\nclip_fraction = 0.2\n", "health.clip_fraction"),
    ("spectrum_window = 'kaiser'\n", "spectrum_window"),
    ("ring_s = 1.0\n", "ring_s"),
    ("typo = 1\n", "typo"),
])
def test_bad_settings_name_the_field(tmp_path: Path, toml: str, field: str) -> None:
    cfg = tmp_path / "daq.toml"
    cfg.write_text(toml)
    with pytest.raises(SettingsError, match=field.replace(".", r"\.")):
        load_settings(DaqSettings, cfg, "MICROVIB_DAQ_", environ={})


def test_plant_whose_channels_cannot_span_is_refused(tmp_path: Path) -> None:
    info = plant_info(triax_channels(angles_deg=(0.0, 180.0)))  # two triaxes on a line
    with pytest.raises(SpanError, match=r"span only 5 of 6 DOF.*unobservable motion"):
        DaqService(FakeLink(), DaqSettings(recordings_dir=str(tmp_path)), info)  # type: ignore[arg-type]
