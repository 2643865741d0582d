"""Modal damping stated in the rig ([modal_damping]): validation, exactly the stated ratio
in every mode of the linearisation, the leg dampers replaced, and the nonlinear and linear
plants still agreeing (the damping is a generalised force of the nonlinear model)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.plant_sim.core import analysis as an
from microvib.plant_sim.core.linear import LinearModel, linear_model
from microvib.plant_sim.core.modes import modes_of
from microvib.plant_sim.core.params import plant_params
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import ModalDamping, Rig, RigError, rig_from_dict
from tests.plant_sim.conftest import paper_dict

RATIOS = (0.01, 0.015, 0.02, 0.03, 0.04, 0.05)


def _with(rig: Rig, **kw: object) -> Rig:
    return rig.model_copy(update={"modal_damping": ModalDamping(**kw)})


def damping_ratios(lm: LinearModel) -> np.ndarray:
    """The modes' damping ratios (6,) from the eigenvalues of the mechanical state matrix,
    in the order `microvib modes` lists the undamped modes (each eigenvector matched to the
    mode it projects on most, which also tells apart the two of a degenerate pair)."""
    lam, vec = np.linalg.eig(lm.a[:12, :12])
    upper = lam.imag > 0
    lam, vec = lam[upper], vec[:6, upper]
    phi = np.column_stack([x.shape for x in modes_of(lm.m, lm.k)])
    which = np.argmax(np.abs(phi.T @ lm.m @ vec), axis=0)
    assert sorted(which) == list(range(6))
    out = np.empty(6)
    out[which] = -lam.real / np.abs(lam)
    return out


def _modal_c(lm: LinearModel) -> np.ndarray:
    phi = np.column_stack([x.shape for x in modes_of(lm.m, lm.k)])
    return phi.T @ lm.c @ phi


@pytest.mark.parametrize("as_built", [True, False], ids=["as-built", "nominal"])
def test_one_ratio_gives_two_percent_in_every_mode(paper: Rig, as_built: bool) -> None:
    rig = paper if as_built else paper.model_copy(
        update={"spread": paper.spread.model_copy(update={"enabled": False})})
    lm = linear_model(_with(rig, ratio=0.02))
    assert_allclose(damping_ratios(lm), 0.02, atol=1e-6)
    cm = _modal_c(lm)  # diagonal in the modes: classical damping
    assert np.abs(cm - np.diag(np.diag(cm))).max() < 1e-9 * np.abs(np.diag(cm)).max()
    undamped = modes_of(linear_model(rig).m, linear_model(rig).k)
    assert [x.freq_hz for x in modes_of(lm.m, lm.k)] == pytest.approx(
        [x.freq_hz for x in undamped], rel=1e-9)  # damping leaves K and M alone


@pytest.mark.parametrize("as_built", [True, False], ids=["as-built", "nominal"])
def test_a_ratio_per_mode_in_the_order_modes_are_listed(paper: Rig, as_built: bool) -> None:
    rig = paper if as_built else paper.ideal()
    lm = linear_model(_with(rig, ratios=RATIOS))
    assert_allclose(damping_ratios(lm), RATIOS, atol=1e-6)


def test_modal_damping_replaces_the_leg_dampers(paper: Rig) -> None:
    p = plant_params(_with(paper, ratio=0.02))
    assert np.all(p.legp[:, 2] == 0.0) and np.abs(p.c_modal).max() > 0
    assert_allclose(linear_model(_with(paper, ratio=0.02)).c, p.c_modal, rtol=0,
                    atol=1e-6 * np.abs(p.c_modal).max())
    assert np.all(plant_params(paper).c_modal == 0.0) and np.all(plant_params(paper).legp[:, 2] > 0)


@pytest.mark.parametrize("section,field", [
    ({"ratio": 1.0}, "modal_damping.ratio"),
    ({"ratio": -0.01}, "modal_damping.ratio"),
    ({"ratios": [0.02] * 5}, "modal_damping.ratios"),
    ({"ratios": [0.02] * 7}, "modal_damping.ratios"),
    ({"ratios": [0.02] * 5 + [1.5]}, "modal_damping.ratios"),
    ({"ratio": 0.02, "ratios": [0.02] * 6}, "modal_damping"),
    ({}, "modal_damping"),
    ({"zeta": 0.02}, "modal_damping.zeta"),
])
def test_bad_modal_damping_names_the_field(section: dict, field: str) -> None:
    d = paper_dict()
    d["modal_damping"] = section
    with pytest.raises(RigError) as exc:
        rig_from_dict(d, "rig")
    assert f"rig: {field}" in str(exc.value), str(exc.value)


def test_the_section_round_trips_through_toml(paper: Rig) -> None:
    import tomllib

    from microvib.plant_sim.core.rig import rig_to_toml

    for kw in ({"ratio": 0.02}, {"ratios": RATIOS}):
        rig = _with(paper, **kw)
        assert rig_from_dict(tomllib.loads(rig_to_toml(rig))) == rig


def test_nonlinear_and_linear_plants_agree_with_modal_damping(paper: Rig) -> None:
    """Lines at the x, rz and z modes (where the damping sets the response) plus one above
    them: the two plants' line amplitudes within 0.5 %, as without modal damping."""
    rig = _with(paper.ideal(), ratio=0.02)
    mg = 9.80665e-3
    lines = {1.7: np.array([5 * mg, 0, 0, 0, 0, 0]), 2.34: np.array([0, 0, 0, 0, 0, 0.05]),
             3.75: np.array([0, 0, 5 * mg, 0, 0, 0]), 20.0: np.array([0, 3 * mg, 0, 0.2, 0, 0])}
    forces = {f: an.line_forces(rig, f, t) for f, t in lines.items()}
    drive = an.synthesize(forces, 14000, 4000)
    acc = {kind: an.run(Plant(rig, kind), drive) for kind in ("linear", "nonlinear")}
    scale = np.array([1.0] * 3 + [0.1] * 3)
    for f, tgt in lines.items():
        lin = np.abs(an.demodulate(acc["linear"], f, 4000)) * scale
        nl = np.abs(an.demodulate(acc["nonlinear"], f, 4000)) * scale
        ref = np.maximum(lin, np.abs(tgt * scale).max())
        assert (np.abs(nl - lin) / ref).max() < 0.005, (f, lin, nl)


def test_a_free_mode_of_the_nonlinear_plant_decays_at_the_stated_ratio(paper: Rig) -> None:
    """The rz mode released from rest (1 urad): its energy falls as exp(-2 zeta omega t)."""
    rig = _with(paper.ideal(), ratio=0.02)
    plant = Plant(rig, "nonlinear")
    lm = plant.model
    rz = modes_of(lm.m, lm.k)[2]
    assert rz.dominant == "rz"
    x0 = np.zeros(12)
    x0[:6] = 1e-6 * rz.shape / np.abs(rz.shape).max()
    plant.set_state(x0)
    e0 = plant.energy_j()
    n = 10_000  # 2 s
    plant.step_block(0, np.zeros((n, 6)), np.zeros((n, plant.n_channels)), np.zeros((n, 6)))
    expected = np.exp(-2 * 0.02 * 2 * np.pi * rz.freq_hz * n / 5000.0)
    assert plant.energy_j() / e0 == pytest.approx(expected, rel=0.05)
