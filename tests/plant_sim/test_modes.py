"""Modal analysis: Table 1 on the paper rig; any rig agrees with the eigenproblem and with
the nonlinear plant's free response."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from microvib.plant_sim.core.linear import linear_model
from microvib.plant_sim.core.modes import modes
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig

TABLE_1 = [(1.6473, "x"), (1.6473, "y"), (2.3519, "rz"), (3.7542, "z"), (4.1668, "rx"),
           (4.1669, "ry")]


@pytest.mark.parametrize("as_built", [False, True])
def test_paper_rig_reproduces_table_1(paper: Rig, as_built: bool) -> None:
    rig = paper if as_built else paper.ideal()
    got = modes(rig)
    for mode, (freq, dom) in zip(got, TABLE_1, strict=True):
        assert abs(mode.freq_hz / freq - 1) < 0.01, (mode.n, mode.freq_hz, freq)
        assert mode.dominant == dom, (mode.n, mode.dominant, dom)


def test_modes_solve_the_generalised_eigenproblem(other: Rig) -> None:
    lm = linear_model(other)
    got = modes(other)
    w2 = scipy.linalg.eigh(lm.k, lm.m, eigvals_only=True)
    np.testing.assert_allclose([md.freq_hz for md in got], np.sqrt(w2) / (2 * np.pi),
                               rtol=1e-10)
    for md in got:
        w = 2 * np.pi * md.freq_hz
        np.testing.assert_allclose(lm.k @ md.shape, w**2 * lm.m @ md.shape,
                                   atol=1e-9 * np.abs(lm.k @ md.shape).max())
        assert md.shape @ lm.m @ md.shape == pytest.approx(1.0)


def _frequency_from_crossings(signal: np.ndarray, fs: float) -> float:
    s = np.sign(signal)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    # sub-sample crossing times by linear interpolation
    t = (idx + signal[idx] / (signal[idx] - signal[idx + 1])) / fs
    return float((len(t) - 1) / (2 * (t[-1] - t[0])))


def test_nonlinear_free_response_oscillates_at_the_modes(other: Rig) -> None:
    """Kick the nonlinear plant along each mode shape (1e-4 scale) and time its zero
    crossings in modal coordinates: the frequency agrees with `modes` within 0.2 %."""
    rig = other.ideal()
    lm = linear_model(rig)
    b = 5000
    volts, fapp = np.zeros((b, 14)), np.zeros((b, 6))
    for md in modes(rig):
        plant = Plant(rig, "nonlinear", max_block=b)
        x0 = np.zeros(12)
        x0[6:] = 1e-4 * md.shape * 2 * np.pi * md.freq_hz  # ~1e-4 m / rad amplitude
        plant.set_state(x0)
        n_blocks = max(2, int(np.ceil(6 / md.freq_hz)))  # about 6 periods
        eta = []
        for n in range(n_blocks):
            plant.step_block(n * b, np.zeros((b, 6)), volts, fapp)
            eta.append(plant.accel_true[:b] @ (lm.m @ md.shape))
        f = _frequency_from_crossings(np.concatenate(eta), 5000.0)
        assert f == pytest.approx(md.freq_hz, rel=2e-3), (md.n, f, md.freq_hz)


def test_plant_info_carries_the_modes_the_ui_shows(paper: Rig) -> None:
    from microvib.plant_sim.core.info import plant_info
    from microvib.proto import messages as msg
    from microvib.proto.codec import Codec

    rig = paper
    info = Codec(msg.PlantInfo).decode(Codec(object).encode(plant_info(rig, "sim")))
    assert [(x.n, x.dominant) for x in info.modes] == [(x.n, x.dominant) for x in modes(rig)]
    assert [x.freq_hz for x in info.modes] == pytest.approx([x.freq_hz for x in modes(rig)])
    assert info.modes[0].description.startswith("Translation")
