"""Drive accuracy in closed loop (paper Tables 3-5), iteration, and the paper's argument."""

import itertools

import numpy as np
import pytest

from microvib.controller.core.drive import (
    Bands,
    evaluate,
    forces_for,
    line_status,
    regularised_inverse,
    worst_status,
)
from microvib.controller.core.laws import Eq15, secant_update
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
    f1 = Eq15(1.0, cond_soft=1e9).update(f, measured, target, np.zeros((1, 6)), inv)
    np.testing.assert_allclose(np.einsum("lij,lj->li", h, f1), target, atol=1e-12)


def test_eq15_leaves_errors_inside_the_noise_alone():
    """An error within 2 standard uncertainties gives no correction; a larger one is
    corrected by the part beyond them; an ill-conditioned line gets a smaller gain."""
    h = np.broadcast_to(np.eye(6, dtype=complex), (1, 6, 6)).copy()
    target = np.ones((1, 6), complex)
    measured = target + np.array([[0.01, 0.05, 0, 0, 0, 0]])
    u = np.full((1, 6), 0.01)
    f1 = Eq15(1.0).update(target.copy(), measured, target, u, h)
    np.testing.assert_allclose(f1 - target, [[0, -0.03, 0, 0, 0, 0]], atol=1e-15)
    bad = h.copy()
    bad[0, 0, 0] = 1e3  # cond 1000: gain 1 * 100 / 1000
    f2 = Eq15(1.0, noise_k=0.0).update(target.copy(), measured, target, u, bad)
    np.testing.assert_allclose((f2 - target)[0, 1], -0.1 * 0.05 * 1.0, rtol=1e-12)


def test_evaluate_signs_and_offaxis():
    targets = np.array([[1.0, 0, 0, 0, 0, 0]], complex)
    measured = np.array([[0.9, 0.01, 0, 0.2, 0, 0]], complex)
    u = np.full((1, 6), 1e-3)
    ev = evaluate(np.array([5.0]), targets, measured, u, Bands(5.0, 30.0, 0.15), 2.0)
    x, y, rx = ev.results[0], ev.results[1], ev.results[3]
    assert x.error_pct == pytest.approx(-10.0) and x.status == "alarm"
    assert y.offaxis_pct == pytest.approx(1.0) and y.status == "pass"
    assert rx.offaxis_pct == pytest.approx(100 * 0.2 * 0.15 / 1.0)  # alpha r vs a
    assert ev.worst == "alarm" and x.uncertainty == 1e-3 and x.window_s == 2.0


def test_line_status_takes_the_uncertainty_into_account():
    """Bands crossed by more than 5 u: alarm / abort; inside by 2 u: pass; else uncertain."""
    assert line_status(4.0, 0.4, 5.0, 30.0) == "pass"
    assert line_status(4.5, 0.4, 5.0, 30.0) == "uncertain"
    assert line_status(6.9, 0.4, 5.0, 30.0) == "uncertain"
    assert line_status(7.1, 0.4, 5.0, 30.0) == "alarm"
    assert line_status(40.0, 2.4, 5.0, 30.0) == "alarm"  # could be 28 %: not an abort
    assert line_status(40.0, 1.0, 5.0, 30.0) == "abort"
    assert line_status(float("nan"), 0.0, 5.0, 30.0) == "abort"
    # u over two abort bands: the window did not separate the line (vlight001's monitor
    # fit, a harmonic 0.15 Hz away): uncertain, not the abort it was
    assert line_status(616.5, 110.0, 5.0, 30.0) == "uncertain"
    assert line_status(400.0, 59.0, 5.0, 30.0) == "abort"
    assert worst_status(["pass", "uncertain", "pass"]) == "uncertain"


# The paper's Tables 3-5 and the 10 % stiffness argument run against the emulated rig
# (nonlinear, noise, spread, DAQ reduction) in test_with_plant_sim.py; this fake plant
# keeps the controller's own checks independent of plant_sim.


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


def test_secant_update_learns_the_rig_along_a_step():
    """An identified FRF wrong in its weak direction (where a Newton step overshoots): one
    measured step refines it so that H dF = dA, and the next step lands on the target."""
    rng = np.random.default_rng(8)
    h_true = rng.normal(size=(1, 6, 6)) + 1j * rng.normal(size=(1, 6, 6))
    u, s, vh = np.linalg.svd(h_true[0])
    wrong = h_true.copy()
    wrong[0] += -1.8 * s[-1] * np.outer(u[:, -1], vh[-1])  # weak direction flipped
    target = rng.normal(size=(1, 6)) + 0j
    inv_wrong = np.linalg.inv(wrong)
    f0 = np.einsum("lij,lj->li", inv_wrong, target)
    a0 = np.einsum("lij,lj->li", h_true, f0)
    law = Eq15(1.0, noise_k=0.0, cond_soft=1e9)
    f1 = law.update(f0, a0, target, np.zeros((1, 6)), inv_wrong)
    a1 = np.einsum("lij,lj->li", h_true, f1)
    h2, inv2 = secant_update(wrong, inv_wrong, f1 - f0, a1 - a0, np.zeros(1))
    np.testing.assert_allclose(h2[0] @ (f1 - f0)[0], (a1 - a0)[0], atol=1e-12)
    f2 = law.update(f1, a1, target, np.zeros((1, 6)), inv2)
    a2 = np.einsum("lij,lj->li", h_true, f2)
    assert np.abs(a2 - target).max() < 0.5 * np.abs(a1 - target).max()
    same = secant_update(wrong, inv_wrong, f1 - f0, a1 - a0, np.full(1, 1e9))
    np.testing.assert_array_equal(same[0], wrong)  # a step lost in the noise teaches nothing


def test_the_monitors_verdict_is_evaluates_worst_status_and_text() -> None:
    """drive.verdict (vectorised, for monitor windows) says what drive.evaluate says:
    the same worst status and text, on random lines with errors, residuals, NaNs and
    uncertainties across the bands."""
    from microvib.controller.core.drive import Bands, evaluate, verdict

    rng = np.random.default_rng(7)
    seen = set()
    for case in range(400):
        n = int(rng.integers(1, 9))
        freqs = np.round(rng.uniform(5, 300, n), 3)
        targets = np.where(rng.random((n, 6)) < 0.5, 0.0, rng.uniform(0.01, 1, (n, 6))) \
            * np.exp(1j * rng.uniform(0, 6.3, (n, 6)))
        if case % 7 == 0:
            targets[:] = 0.0
            targets[0, int(rng.integers(6))] = 0.3
        measured = targets * (1 + rng.normal(0, 10 ** rng.uniform(-3, 0), (n, 6))) \
            + rng.normal(0, 10 ** rng.uniform(-4, -1), (n, 6))
        u = np.abs(rng.normal(0, 10 ** rng.uniform(-4, -1), (n, 6)))
        if case % 11 == 0:
            measured[int(rng.integers(n)), int(rng.integers(6))] = np.nan
        if case % 13 == 0:
            u[int(rng.integers(n)), int(rng.integers(6))] = np.inf
        bands = Bands(float(rng.uniform(1, 10)), float(rng.uniform(10, 40)), 0.15)
        ev = evaluate(freqs, targets, measured, u, bands)
        assert verdict(freqs, targets, measured, u, bands) == (ev.worst, ev.worst_text)
        seen.add(ev.worst)
    assert seen == {"pass", "uncertain", "alarm", "abort"}
