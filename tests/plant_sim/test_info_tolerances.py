"""The channel table states the calibration tolerances the emulated rig draws its errors
from: sensitivity_tol_rel = the sensitivity spread (0 when off), alignment_tol_rad = the
misalignment's standard deviation per tilt angle; and they reach the wire."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.plant_sim.core.info import channel_infos, plant_info
from microvib.plant_sim.core.params import plant_params
from microvib.plant_sim.core.rig import Rig
from microvib.proto import messages as m
from microvib.proto.codec import decode, encode


def test_paper_rig_tolerances(paper: Rig) -> None:
    chans = channel_infos(paper)
    assert {c.sensitivity_tol_rel for c in chans} == {paper.spread.sensitivity_rel}
    assert {c.alignment_tol_rad for c in chans} == {paper.sensors.misalignment_rad}
    info = decode(encode(plant_info(paper, "nonlinear")), m.PlantInfo)
    assert info.channels == chans


def test_ideal_rig_states_no_tolerance(paper: Rig) -> None:
    chans = channel_infos(paper.ideal())
    assert all(c.sensitivity_tol_rel == 0.0 and c.alignment_tol_rad == 0.0 for c in chans)
    off = paper.model_copy(update={"spread": paper.spread.model_copy(update={"enabled": False})})
    assert all(c.sensitivity_tol_rel == 0.0 for c in channel_infos(off))


def test_the_tilt_angles_have_the_stated_deviation(paper: Rig) -> None:
    """Each of the two tilts of a sensing axis is N(0, alignment_tol_rad^2): checked over
    many seeds of the paper rig (12 channels each)."""
    tilts = []
    for seed in range(60):
        p = plant_params(paper.model_copy(update={"seed": seed}))
        for d0, d in zip(p.dir_nominal, p.dir_true, strict=True):
            e1 = np.cross(d0, [0.0, 0.0, 1.0] if abs(d0[2]) < 0.9 else [1.0, 0.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(d0, e1)
            tilts += [d @ e1, d @ e2]
    tol = channel_infos(paper)[0].alignment_tol_rad
    assert np.std(tilts) == pytest.approx(tol, rel=0.08)  # 1440 draws: ~2 % standard error
    assert abs(np.mean(tilts)) < 4 * tol / np.sqrt(len(tilts))
