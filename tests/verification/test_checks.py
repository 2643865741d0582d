"""The verification's own parts, without a lab: its independent estimator agrees with the
shared one, its random cases are what they claim, and its checks can fail."""

from __future__ import annotations

import numpy as np
import pytest

from microvib import verification as ver
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import estimation as est
from microvib.proto import messages as m
from microvib.verify import _strong_figures, cases_for, rig_model

FS = 5000


def _signal(k: np.ndarray, freqs: np.ndarray, amp: np.ndarray) -> np.ndarray:
    return sum((amp[i][None, :] * np.exp(2j * np.pi * ((f * k) % FS) / FS)[:, None]).real
               for i, f in enumerate(freqs))


def test_independent_fit_equals_the_shared_estimator() -> None:
    rng = np.random.default_rng(5)
    freqs = np.array([7.4535, 33.0, 33.71, 151.25])
    amp = rng.normal(size=(4, 6)) + 1j * rng.normal(size=(4, 6))
    k0 = 9_876_543
    k = np.arange(k0, k0 + 10_000)
    x = _signal(k, freqs, amp) + 1e-3 * rng.standard_normal((len(k), 6)) + 0.1
    for taper in ("rect", "hann"):
        ours = ver.fit_phasors(x, k, freqs, taper)
        shared = est.fit_lines(x, k0, freqs, FS, taper).phasors
        np.testing.assert_allclose(ours, shared, atol=1e-10)


def test_independent_reduction_recovers_rigid_motion() -> None:
    rig = load_rig("paper")
    chans = rig.channels()
    pos = np.array([c[1] for c in chans], float)
    d = np.array([c[2] for c in chans], float)
    acc6 = np.random.default_rng(1).normal(size=(50, 6))
    reading = acc6 @ np.hstack([d, np.cross(pos, d)]).T
    sens = np.full(len(chans), 0.1)
    got = ver.reduce_channels(reading * sens, pos, d, sens, np.full(len(chans), 5e-6))
    np.testing.assert_allclose(got, acc6, atol=1e-12)



def test_independent_fit_takes_the_pipelines_harmonics_and_products() -> None:
    """The independent check fits what the pipeline fits beside the lines (harmonics 2-3,
    near intermodulation products, and the nearer ones a window's length separates), over
    the suite's line sets: a product fitted on one side only would read as an error of the
    other."""
    n_products, n_close = 0, 0
    for rig_name in ("paper", "light-payload"):
        for spec in cases_for(rig_name, 50, 1, "mixed"):
            freqs = np.array([ln["freq_hz"] for ln in spec["lines"]])  # type: ignore[index]
            for window_s in (None, 0.4, 1.0, 1.8608, 10.0):
                mine = ver._with_harmonics(freqs, window_s=window_s)
                shared = est.harmonics(freqs, ver.HARMONICS, FS / 2, window_s=window_s)
                np.testing.assert_array_equal(mine[:len(freqs)], freqs)
                np.testing.assert_allclose(mine[len(freqs):], shared, rtol=0, atol=1e-9)
                is_product = [not any(abs(f - n * g) < 1e-6 for g in freqs for n in (2, 3))
                              for f in shared]
                if window_s is None:
                    n_products += sum(is_product)
                else:
                    dist = [np.min(np.abs(freqs - f)) for f in shared]
                    n_close += sum(p and d < est.INTERMOD_MIN_SEP_HZ
                                   for p, d in zip(is_product, dist, strict=True))
    assert n_products > 50  # the suite does have products to fit
    assert n_close > 20  # ... and products nearer than 0.5 Hz that a long window separates


def test_a_product_near_a_line_is_fitted_where_the_window_separates_it() -> None:
    """A product 0.415 Hz from a line (light rig, vlight010: 198.82 - 5.3742 Hz beside
    193.031 Hz) is fitted in a 1.86 s window (0.77 bins), not in a 0.5 s one (0.21 bins),
    and never one nearer to another fitted frequency than a quarter bin."""
    freqs = np.array([5.3742, 186.799, 193.031, 198.82])
    assert 193.4458 in est.harmonics(freqs, 3, FS / 2, window_s=1.8608)
    assert 193.4458 not in est.harmonics(freqs, 3, FS / 2, window_s=0.5)
    assert 193.4458 not in est.harmonics(freqs, 3, FS / 2)  # no window: 0.5 Hz apart
    for window_s in (0.6, 1.0, 1.8608, 4.0):
        fitted = np.concatenate([freqs, est.harmonics(freqs, 3, FS / 2, window_s=window_s)])
        gaps = np.abs(fitted[:, None] - fitted[None, :])[np.triu_indices(len(fitted), 1)]
        assert gaps.min() >= min(est.INTERMOD_MIN_SEP_BINS / window_s, 0.5) - 1e-9


@pytest.mark.parametrize("rig_name", ["paper", "light-payload"])
def test_random_cases_are_seeded_in_band_and_inside_the_limits(rig_name: str) -> None:
    model = rig_model(load_rig(rig_name))
    a, b = cases_for(rig_name, 12, 7, "mixed"), cases_for(rig_name, 12, 7, "mixed")
    assert a == b  # seeded
    near_modes = 0
    for spec in a:
        freqs = np.array([ln["freq_hz"] for ln in spec["lines"]])  # type: ignore[index]
        assert 1 <= len(freqs) <= 8 and np.all(np.diff(freqs) >= 0.6)
        assert np.all((freqs >= model.band_hz[0]) & (freqs <= model.band_hz[1]))
        near_modes += sum(any(abs(f / fm - 1) < 0.07 for fm in model.modes_hz) for f in freqs)
        targets = np.zeros((len(freqs), 6), complex)
        for i, ln in enumerate(spec["lines"]):  # type: ignore[arg-type]
            for a_i, key in enumerate(ver.UNIT):
                targets[i, a_i] = ln.get(key, 0.0) * ver.SCALE[a_i]
        peak, _rms, stroke, _speed = ver.leg_loads(model, freqs, targets)
        assert peak <= 0.61 * model.peak_force_n and stroke <= 0.61 * model.stroke_m
    if model.modes_hz:
        assert near_modes >= 5  # lines at and next to the in-band modes


def _rec_and_results(truth_scale: float, reported_scale: float, status: str):
    """A synthetic recording of one 20 Hz x line and its published result row."""
    rig = load_rig("paper")
    chans = rig.channels()
    pos = np.array([c[1] for c in chans], float)
    d = np.array([c[2] for c in chans], float)
    k = np.arange(1000, 1000 + 10_000)
    amp = np.zeros((1, 6), complex)
    amp[0, 0] = 0.02
    acc6 = _signal(k, np.array([20.0]), amp)
    sens = np.full(len(chans), 0.1)
    rec = {"volts": acc6 @ np.hstack([d, np.cross(pos, d)]).T * sens, "k": k,
           "truth": acc6 * truth_scale, "k_true": k, "position_m": pos, "direction": d,
           "sensitivity": sens, "noise_density": np.full(len(chans), 5e-6)}
    rows = [m.LineResult(axis=ax, freq_hz=20.0, target=0.02 if ax == "x" else 0.0,
                         actual=(0.02 * reported_scale if ax == "x" else 0.0), phase_rad=0.0,
                         error_pct=0.0, offaxis_pct=0.0, status=status, uncertainty=2e-5,
                         window_s=2.0, window_k0=1000) for ax in ver.AXES]
    return rec, rows


def test_checks_pass_a_true_result_and_catch_every_kind_of_lie() -> None:
    rec, rows = _rec_and_results(1.0, 1.0, "pass")
    assert ver.check_run("ok", rows, rec, 5.0).failures == []
    rec, rows = _rec_and_results(1.0, 1.01, "pass")  # reported is not what the raw say
    assert any("raw channels" in f for f in ver.check_run("a", rows, rec, 5.0).failures)
    rec, rows = _rec_and_results(1.0, 1.0, "alarm")  # an alarm on a line that is fine
    assert any("false alarm" in f for f in ver.check_run("b", rows, rec, 5.0).failures)
    rec, rows = _rec_and_results(0.97, 1.0, "pass")  # the truth is 3 % (30 u) off
    assert any("true motion" in f for f in ver.check_run("c", rows, rec, 5.0).failures)


@pytest.mark.parametrize("fail", [False, True])
def test_verify_removes_its_work_folder_unless_a_case_failed(
        fail: bool, tmp_path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """`microvib verify` without --keep works in a fresh temporary folder: gone afterwards
    when every case passed; when one failed, its recordings stay and the folder is named
    (it was neither: each failing run left hundreds of MB in an unnamed /tmp folder)."""
    import tempfile

    from microvib import verify

    def fake_group(rig_name, seed, specs, folder, iterate, **kw):  # type: ignore[no-untyped-def]
        out = []
        for raw in specs:
            (folder / f"20260101T000000_{raw['name']}_uid.h5").write_bytes(b"x" * 10)
            case = verify.CaseResult(str(raw["name"]), rig_name, raw)
            if fail and raw["name"] == "vpaper001":
                case.failures.append("plain: ended FAULT (test)")
            out.append(case)
        return out

    monkeypatch.setattr(verify, "run_group", fake_group)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert verify.command("verify", ["--rig", "paper", "--cases", "2"]) == 1  # no lines
    left = list(tmp_path.glob("microvib-verify-*"))
    err = capsys.readouterr().err
    if fail:
        assert len(left) == 1 and len(list(left[0].glob("*.h5"))) == 2
        assert str(left[0]) in err and "vpaper001" in err
    else:
        assert left == [] and "kept" not in err


def test_a_case_that_cannot_be_run_is_that_cases_failure() -> None:
    """A controller left in FAULT by one case (the DAQ's liveliness lost on a loaded host)
    made the next case's run raise FaultLatched, which ended `microvib verify` with a
    traceback and no figures (10 light-rig cases lost, twice). Now that case fails, saying
    why, and the suite goes on."""
    from microvib import verify
    from microvib.master_ui.shell.runner import FaultLatched

    class Runner:
        def __init__(self, exc: Exception | None) -> None:
            self.exc = exc

        def run(self, spec: object) -> str:
            if self.exc:
                raise self.exc
            return "outcome"

    spec = cases_for("paper", 1, 1, "stepped")[0]
    case = verify.CaseResult(str(spec["name"]), "paper", spec)
    got = verify._run_case(Runner(FaultLatched("the controller is in FAULT (daq lost)")),  # type: ignore[arg-type]
                           spec, case, "plain")  # type: ignore[arg-type]
    assert got is None and case.failures == [
        "plain: not run: FaultLatched: the controller is in FAULT (daq lost)"]
    assert verify._run_case(Runner(None), spec, case, "iterated") == "outcome"  # type: ignore[arg-type]
    assert len(case.failures) == 1
    with pytest.raises(KeyError):  # a defect of verify itself still ends it
        verify._run_case(Runner(KeyError("x")), spec, case, "plain")  # type: ignore[arg-type]


def test_the_strong_lines_figures_single_out_those_whose_u_allows_1_pct() -> None:
    """Of the lines >= 20 u, those with u <= 0.33 % of the target (1 % >= 3 u) get their
    own share and largest true error: the part of the 1 % point an honest u allows."""
    def line(target: float, u: float, truth: float) -> ver.LineCheck:
        return ver.LineCheck(10.0, "x", target, truth, u, truth, truth, "pass", target)
    lines = [line(1.0, 0.002, 1.004), line(1.0, 0.003, 0.985), line(1.0, 0.04, 1.05),
             line(1.0, 0.2, 1.3)]  # the last is weak (5 u)
    got = _strong_figures(lines, [])
    assert got["strong_lines"] == 3
    assert got["strong_u_le_0p33_frac_true_le_1pct"] == 0.5
    assert got["strong_u_le_0p33_max_true_error_pct"] == pytest.approx(1.5)
    assert got["strong_frac_u_le_0p33_pct"] == pytest.approx(2 / 3)
    # within 1 % or 3 u: 1.004 (1 %) and 1.05 (3 u = 0.12) are, 0.985 is not (3 u = 0.009)
    assert got["strong_frac_true_le_1pct_or_3u"] == pytest.approx(2 / 3)
    off = [ver.LineCheck(10.0, "y", 0.0, 0.02, 0.004, 0.02, 0.02, "uncertain", 1.0),
           ver.LineCheck(10.0, "z", 0.0, 0.009, 0.002, 0.009, 0.009, "uncertain", 1.0)]
    got = _strong_figures(lines, off)  # 0.02 > max(0.01, 0.012); 0.009 <= 1 %
    assert got["offaxis_strong_frac_true_le_1pct_or_3u"] == pytest.approx(0.5)
