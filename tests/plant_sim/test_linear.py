"""Linearisation, ZOH discretisation and the model FRF against the emulated plant."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from microvib.plant_sim.core import analysis as an
from microvib.plant_sim.core.linear import frf_model, linear_model
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig


def test_zoh_is_exact(other: Rig) -> None:
    lm = linear_model(other)
    np.testing.assert_allclose(lm.ad, scipy.linalg.expm(lm.a * lm.dt_s), atol=1e-12)
    # Bd = int_0^dt e^(A s) ds B, by a fine trapezoid
    s = np.linspace(0, lm.dt_s, 401)
    ints = np.array([scipy.linalg.expm(lm.a * si) @ lm.b for si in s])
    np.testing.assert_allclose(lm.bd, np.trapezoid(ints, s, axis=0), rtol=1e-5,
                               atol=1e-9 * np.abs(lm.bd).max())


def test_paper_regression_values_at_100_hz(ideal: Rig) -> None:
    """paper-rig.md's |H(100 Hz)| rows (no movers there; ours add 0.05 kg per leg: ~1 %)."""
    h = np.abs(frf_model(ideal, [100.0], continuous=True)[0])
    np.testing.assert_allclose(h[0], [0.0105, 0.0105, 0.0185, 0.0080, 0.0080, 0.0185],
                               rtol=0.015)
    np.testing.assert_allclose(h[2], 0.0212, rtol=0.015)
    np.testing.assert_allclose(h[5], 0.134, rtol=0.015)


def test_discrete_frf_is_the_continuous_one_behind_a_hold(ideal: Rig) -> None:
    """Sampled at the tick starts with the command held over each tick: about the hold's
    half-tick delay (a little more at 300 Hz, where the coil current settles within the
    tick), and within 1 % in magnitude up to 300 Hz."""
    f = np.array([5.0, 50.0, 300.0])
    hd = frf_model(ideal, f)
    hc = frf_model(ideal, f, continuous=True)
    np.testing.assert_allclose(np.abs(hd), np.abs(hc), rtol=0.01)
    extra = np.angle(hd / hc) + np.pi * f[:, None, None] * 2e-4  # beyond half a tick, rad
    assert np.abs(extra[:2]).max() < 0.01 and np.abs(extra[2]).max() < 0.05
    assert np.abs(np.angle(hd[2] / hc[2])).min() > 0.15  # the hold is really there


@pytest.mark.parametrize("kind", ["nonlinear", "linear"])
def test_frf_model_is_what_the_emulated_rig_shows(paper: Rig, kind: str) -> None:
    """Sine on one leg at a time, synchronous demodulation of the true acceleration at O:
    element-wise within 0.1 % (complex) of frf_model, spread included (it is seeded)."""
    rig = paper.model_copy(update={"sensors": paper.ideal().sensors})
    for f in (20.0, 150.0, 300.0):
        h_model = frf_model(rig, [f])[0]
        for leg in (0, 3):
            amp = np.zeros(6, complex)
            amp[leg] = 1.0
            forces = an.synthesize({f: amp}, 6000, 1500)
            acc = an.run(Plant(rig, kind), forces)
            h = an.demodulate(acc, f, 2500)
            np.testing.assert_allclose(h, h_model[:, leg], rtol=0,
                                       atol=1e-3 * np.abs(h_model[:, leg]).max())
