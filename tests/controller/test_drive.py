"""Drive accuracy in closed loop (paper Tables 3-5), iteration, and the paper's argument."""

import itertools

import numpy as np
import pytest

from microvib.controller.core.drive import evaluate, forces_for, regularised_inverse
from microvib.controller.core.laws import Eq15
from microvib.proto.testspec import load_tests, parse_spec
from tests.controller.closedloop import make_loop, model_frf_msg, run_spec
from tests.controller.fakes import LinearPlant, paper_rig


def test_regularised_inverse():
    rng = np.random.default_rng(3)
    h = rng.normal(size=(2, 6, 6)) + 1j * rng.normal(size=(2, 6, 6))
    inv = regularised_inverse(h, 1e6)
    np.testing.assert_allclose(inv.h_inv @ h, np.broadcast_to(np.eye(6), (2, 6, 6)),
                               atol=1e-10)
    u, s, vh = np.linalg.svd(h[0])
    s[-1] = s[0] * 1e-9  # nearly singular
    bad = (u * s) @ vh
    r = regularised_inverse(bad[None], 1e3)
    assert r.regularised[0] and r.cond[0] > 1e8
    assert np.linalg.norm(r.h_inv[0], 2) <= 1e3 / s[0] * 0.5 + 1e-12  # bounded gain


def test_eq15_newton_step_is_exact_on_a_linear_plant():
    rng = np.random.default_rng(4)
    h = rng.normal(size=(1, 6, 6)) + 1j * rng.normal(size=(1, 6, 6))
    target = rng.normal(size=(1, 6)) + 0j
    inv = regularised_inverse(h, 1e6).h_inv
    f = forces_for(inv, target) * 1.2  # a 20 % wrong drive
    measured = np.einsum("lij,lj->li", h, f)
    f1 = Eq15(1.0).update(f, measured, target, inv)
    np.testing.assert_allclose(np.einsum("lij,lj->li", h, f1), target, atol=1e-12)


def test_evaluate_signs_and_offaxis():
    targets = np.array([[1.0, 0, 0, 0, 0, 0]], complex)
    measured = np.array([[0.9, 0.01, 0, 0.2, 0, 0]], complex)
    ev = evaluate(np.array([5.0]), targets, measured, 5.0, 30.0, 0.15)
    x, y, rx = ev.results[0], ev.results[1], ev.results[3]
    assert x.error_pct == pytest.approx(-10.0) and x.status == "alarm"
    assert y.offaxis_pct == pytest.approx(1.0) and y.status == "pass"
    assert rx.offaxis_pct == pytest.approx(100 * 0.2 * 0.15 / 1.0)  # alpha r vs a
    assert ev.worst == "alarm"


def _table(preset, iterations):
    errs, offs = [], []
    for spec in load_tests(preset):
        plc, loop = make_loop()
        out = run_spec(plc, loop, spec, iterations=iterations)
        assert out.state == "DONE", (spec.name, out.cause)
        assert len(out.results) == 6
        errs.append(out.errors().max())
        offs.append(out.offaxis().max() if out.offaxis().size else 0.0)
    return max(errs), max(offs)


@pytest.mark.parametrize("preset", ["paper-table3", "paper-table4"])
def test_single_axis_tables(preset):
    e0, o0 = _table(preset, 0)
    e3, o3 = _table(preset, 3)
    print(f"{preset}: no iteration max err {e0:.3f} % off-axis {o0:.3f} %; "
          f"3 iterations {e3:.3f} % off-axis {o3:.3f} %")
    assert e0 <= 2.0 and o0 <= 2.0
    assert e3 <= 0.5 and o3 <= 2.0


def test_table5_six_axes_three_lines_with_noise():
    (spec,) = load_tests("paper-table5")
    plc, loop = make_loop(LinearPlant(paper_rig(), noise_m_s2=5e-4, seed=7))
    out = run_spec(plc, loop, spec)
    assert out.state == "DONE" and len(out.results) == 18
    print(f"paper-table5 (noise 0.05 mg-class): max err {out.errors().max():.3f} %")
    assert out.errors().max() <= 1.0


def test_iterations_converge_from_a_wrong_frf():
    """A model FRF 20 % off (mass) misses; eq. (15) with K = 0.7 converges."""
    spec = parse_spec({"name": "it", "lines": [{"freq_hz": 50.0, "x_mg": 20, "rz_mrad_s2": 500}],
                       "iteration": {"count": 8, "gain": 0.7, "tolerance_pct": 0.1},
                       "abort_pct": 1000, "alarm_pct": 100})
    wrong = LinearPlant(paper_rig(mass_kg=39.0 * 1.2))
    plc, loop = make_loop()
    out = run_spec(plc, loop, spec, frf_msg=model_frf_msg(wrong, np.array([50.0])))
    from microvib.proto import messages as m
    steps = [x for x in out.outbox if isinstance(x, m.ResultsMsg) and not x.final]
    errs = [max(abs(r.error_pct) for r in s.lines if r.target > 0) for s in steps]
    assert errs[0] > 5.0  # the first estimate shows the model error
    assert out.errors().max() < 0.2
    assert all(b < a for a, b in itertools.pairwise(errs))


def test_online_mode_corrects_while_running():
    spec = parse_spec({"name": "on", "lines": [{"freq_hz": 40.0, "y_mg": 10}], "dwell_s": 6.0,
                       "iteration": {"online": True}, "abort_pct": 1000, "alarm_pct": 100})
    wrong = LinearPlant(paper_rig(mass_kg=39.0 * 1.15))
    plc, loop = make_loop()
    out = run_spec(plc, loop, spec, frf_msg=model_frf_msg(wrong, np.array([40.0])))
    assert out.state == "DONE" and out.errors().max() < 1.0


def test_ten_percent_stiffness_error_model_vs_identified():
    """The paper's argument: with the legs 10 % stiffer than nominal, the model FRF misses
    the 5-6 Hz lines by far more than the FRF identified on the rig."""
    rows = [s for s in load_tests("paper-table3") + load_tests("paper-table4")
            if s.lines[0].freq_hz <= 6.0]
    nominal = LinearPlant(paper_rig())
    model_errs, ident_errs = [], []
    for spec in rows:
        spec = spec.model_copy(update={"abort_pct": 1000.0, "alarm_pct": 100.0})
        for frf_msg, errs in ((model_frf_msg(nominal, spec.freqs_hz()), model_errs),
                              (None, ident_errs)):
            plc, loop = make_loop(LinearPlant(paper_rig(stiffness_factor=1.1)))
            out = run_spec(plc, loop, spec, frf_msg=frf_msg)
            assert out.state == "DONE", out.cause
            errs.append(out.errors().max())
    print("10 % stiffer legs, 5-6 Hz rows: model FRF errors",
          [f"{e:.1f}" for e in model_errs], "identified", [f"{e:.2f}" for e in ident_errs])
    assert max(model_errs) > 10.0
    assert max(ident_errs) < 2.0
    assert min(np.array(model_errs) / np.maximum(ident_errs, 1e-3)) > 5.0
