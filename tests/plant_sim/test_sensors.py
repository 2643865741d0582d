"""Accelerometers: what they measure, noise against its density, reproducibility, ADC."""

from __future__ import annotations

import numpy as np
import scipy.signal

from microvib.plant_sim.core import sensors as sn
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig

FS = 5000.0


def _quiet(paper: Rig, **sensors: object) -> Rig:
    return paper.ideal().model_copy(
        update={"sensors": paper.ideal().sensors.model_copy(update=sensors)})


def test_noise_rms_and_psd_match_the_density(paper: Rig) -> None:
    rho = paper.sensors.noise_density_m_s2_rthz
    rig = _quiet(paper, noise=True)
    plant = Plant(rig, "passthrough", max_block=50_000)
    volts, fapp = np.zeros((50_000, 12)), np.zeros((50_000, 6))
    plant.step_block(0, np.zeros((50_000, 6)), volts, fapp)
    a = volts / rig.sensors.sensitivity_v_per_m_s2  # m/s^2
    rms = a.std(axis=0)
    np.testing.assert_allclose(rms, rho * np.sqrt(FS / 2), rtol=0.02)
    _f, psd = scipy.signal.welch(a, fs=FS, nperseg=1024, axis=0)  # one-sided
    np.testing.assert_allclose(psd[5:-5].mean(axis=0), rho**2, rtol=0.03)
    # channels independent, zero mean
    corr = np.corrcoef(a.T)
    assert np.abs(corr - np.eye(12)).max() < 0.03
    assert np.abs(a.mean(axis=0)).max() < 5 * rho * np.sqrt(FS / 2) / np.sqrt(50_000)


def test_noise_is_keyed_on_seed_tick_channel(paper: Rig) -> None:
    a = [sn.normal(5, 1000, c) for c in range(4)]
    assert a == [sn.normal(5, 1000, c) for c in range(4)]
    assert sn.normal(5, 1001, 0) != a[0] and sn.normal(6, 1000, 0) != a[0]
    outs = []
    for b in (7, 50, 500):
        plant = Plant(paper, "linear", max_block=500)
        volts, fapp = np.zeros((3500, 12)), np.zeros((3500, 6))
        cmd = np.random.default_rng(3).standard_normal((3500, 6))
        for k0 in range(0, 3500, b):
            plant.step_block(k0, cmd[k0:k0 + b], volts[k0:k0 + b], fapp[k0:k0 + b])
        outs.append(volts)
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], outs[2])


def test_quantisation_and_clipping(paper: Rig) -> None:
    rig = _quiet(paper, quantise=True, adc_bits=12, adc_range_v=1.0)
    plant = Plant(rig, "passthrough", max_block=100)
    volts, fapp = np.zeros((100, 12)), np.zeros((100, 6))
    cmd = np.linspace(-300, 300, 100)[:, None] * np.ones((1, 6))
    plant.step_block(0, np.clip(cmd, -40, 40), volts, fapp)
    lsb = 2.0 / 2**12
    np.testing.assert_allclose(volts / lsb, np.round(volts / lsb), atol=1e-9)
    assert np.abs(volts).max() <= 1.0 + 1e-12


def test_channels_see_rigid_body_acceleration_with_centripetal_terms(paper: Rig) -> None:
    """Spin the platform about z (state set by hand): a radial channel reads -w^2 r."""
    rig = _quiet(paper)
    plant = Plant(rig, "nonlinear", max_block=1)
    x = np.zeros(12)
    x[11] = 2.0  # rad/s about z
    plant.set_state(x)
    volts, fapp = np.zeros((1, 12)), np.zeros((1, 6))
    plant.step_block(0, np.zeros((1, 6)), volts, fapp)
    a = volts[0] / rig.sensors.sensitivity_v_per_m_s2
    acc = plant.accel_true[0]
    pos = np.array([c[1] for c in rig.channels()])
    dirs = np.array([c[2] for c in rig.channels()])
    expect = dirs @ acc[:3] + np.einsum("ij,ij->i", dirs, np.cross(acc[3:], pos)) \
        + np.einsum("ij,ij->i", dirs, np.cross(x[9:], np.cross(x[9:], pos)))
    np.testing.assert_allclose(a, expect, atol=1e-9)
    # channel A1x at (r cos45, r sin45): centripetal part -w^2 r cos45 along x
    assert abs(np.cross(x[9:], np.cross(x[9:], pos[0]))[0] + 4.0 * pos[0, 0]) < 1e-12


def test_misalignment_tilts_axes_by_about_the_given_angle(paper: Rig) -> None:
    from microvib.plant_sim.core.params import plant_params

    p = plant_params(paper)
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", p.dir_true, p.dir_nominal), -1, 1))
    assert 0.2 * paper.sensors.misalignment_rad < np.sqrt(np.mean(ang**2)) \
        < 3 * paper.sensors.misalignment_rad
    assert np.array_equal(plant_params(paper.ideal()).dir_true, p.dir_nominal)


def test_gravity_tilt_term_when_measured(paper: Rig) -> None:
    """measure_gravity: a static tilt rx adds g sin(rx) on y axes (linear: g rx) and
    g (cos(rx) - 1) on z axes; off by default (AC-coupled IEPE sensors see no static 1 g,
    and the tilt term is left out)."""
    volts = {}
    for kind in ("nonlinear", "linear"):
        for measure in (True, False):
            rig = _quiet(paper, measure_gravity=measure)
            plant = Plant(rig, kind, max_block=1)
            x = np.zeros(12)
            x[3] = 1e-3  # 1 mrad about x, at rest
            plant.set_state(x)
            out, fapp = np.zeros((1, 12)), np.zeros((1, 6))
            plant.step_block(0, np.zeros((1, 6)), out, fapp)
            volts[(kind, measure)] = out[0] / rig.sensors.sensitivity_v_per_m_s2
    g = paper.gravity_m_s2
    y_axes, z_axes, x_axes = [1, 4, 7, 10], [2, 5, 8, 11], [0, 3, 6, 9]
    nl = volts[("nonlinear", True)] - volts[("nonlinear", False)]
    np.testing.assert_allclose(nl[y_axes], g * np.sin(1e-3), rtol=1e-9)
    np.testing.assert_allclose(nl[z_axes], g * (np.cos(1e-3) - 1), rtol=1e-6)
    np.testing.assert_allclose(nl[x_axes], 0.0, atol=1e-15)
    lin = volts[("linear", True)] - volts[("linear", False)]
    np.testing.assert_allclose(lin[y_axes], g * 1e-3, rtol=1e-9)
    np.testing.assert_allclose(lin[z_axes + x_axes], 0.0, atol=1e-15)
