"""Reduction of channels to the 6-DOF acceleration at O: exactness, span refusal, cond."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.daq.core.channels import ChannelTable, ChannelTableError, volts_to_m_s2
from microvib.daq.core.reduction import (
    SpanError,
    build_reduction,
    geometry_matrix,
    reduce_block,
    require_span,
)
from microvib.proto import messages as m
from tests.daq.helpers import MG, rigid_motion, sensor_volts, triax_channels

# The paper's largest levels (Tables 3-5): z 100.71 mg at 100 Hz, rz 7316 mrad/s^2 at 20 Hz,
# and the largest rotation angle, rx 1000 mrad/s^2 at 6 Hz (theta = 7e-4 rad).
LARGEST = [
    (100.0, [0, 0, 100.71 * MG, 0, 0, 0], [0, 0, 0.3, 0, 0, 0]),
    (20.0, [0, 0, 0, 0, 0, 7.31644], [0, 0, 0, 0, 0, 1.1]),
    (6.0, [0, 0, 0, 1.0, 0, 0], [0, 0, 0, -0.4, 0, 0]),
]
TABLE5 = [
    (20.0, np.array([3, 3, 3, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.3, 0.5, 0.6]),
     [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
    (150.0, np.array([3, 2, 1, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.35, 0.4, 0.45]),
     [0.6, 0.5, 0.4, 0.3, 0.2, 0.1]),
    (300.0, np.array([1, 2, 3, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.4, 0.4, 0.4]),
     [1, 2, 3, 4, 5, 6]),
]


def _reduce(table: ChannelTable, volts: np.ndarray, excluded=()) -> np.ndarray:
    red = require_span(build_reduction(table, excluded), table)
    out = np.empty((volts.shape[0], 6))
    reduce_block(volts, red.active, red.matrix_v, out)
    return out


def _rel_err(est: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """Max error of translation (rotation) over the peak of the true translation
    (rotation); a kind absent from the motion is judged against the other kind times 0.1 m."""
    pk_t = np.abs(true[:, :3]).max()
    pk_r = np.abs(true[:, 3:]).max()
    ref_t = pk_t if pk_t > 0 else 0.1 * pk_r
    ref_r = pk_r if pk_r > 0 else pk_t / 0.1
    err = np.abs(est - true)
    return err[:, :3].max() / ref_t, err[:, 3:].max() / ref_r


def test_geometry_rows_are_direction_and_moment_arm() -> None:
    r = np.array([[0.1, 0.2, 0.0]])
    d = np.array([[0.0, 0.0, 1.0]])
    assert_allclose(geometry_matrix(r, d), [[0, 0, 1, 0.2, -0.1, 0]])


def test_calibration_divides_by_sensitivity() -> None:
    table = ChannelTable.from_channels(triax_channels(sensitivity=0.5))
    assert_allclose(volts_to_m_s2(np.full((2, 12), 1.5), table), 3.0)


def test_exact_without_centripetal_on_an_irregular_layout() -> None:
    rng = np.random.default_rng(3)
    chans = [m.ChannelInfo(name=f"c{i}", position_m=list(rng.uniform(-0.15, 0.15, 3)),
                           direction=list(rng.normal(size=3)),
                           sensitivity_v_per_m_s2=float(rng.uniform(0.05, 0.2)),
                           range_v=10.0, bits=24) for i in range(9)]
    table = ChannelTable.from_channels(chans)
    acc, _ = rigid_motion(123, 500, TABLE5)
    est = _reduce(table, sensor_volts(table, acc))
    assert_allclose(est, acc, rtol=0, atol=1e-12 * np.abs(acc).max())


@pytest.mark.parametrize("scale", [1e-4, 1e-3])
def test_small_amplitudes_within_1e6_with_centripetal(scale: float) -> None:
    table = ChannelTable.from_channels(triax_channels())
    for line in [*LARGEST, *TABLE5]:
        f, amp, ph = line
        acc, w = rigid_motion(0, 5000, [(f, np.asarray(amp) * scale, ph)])
        est = _reduce(table, sensor_volts(table, acc, w))
        et, er = _rel_err(est, acc)
        assert max(et, er) < 1e-6, (f, et, er)


def test_largest_levels_within_0p1_percent_with_centripetal() -> None:
    """The neglected w x (w x r) term stays below 0.1 % at the paper's largest levels."""
    table = ChannelTable.from_channels(triax_channels())
    worst = 0.0
    for lines in [[x] for x in LARGEST] + [TABLE5]:
        acc, w = rigid_motion(0, 10_000, lines)
        est = _reduce(table, sensor_volts(table, acc, w))
        worst = max(worst, *_rel_err(est, acc))
    assert worst < 1e-3
    # and it is really there (second order, not zero): an asymmetric layout shows it
    asym = ChannelTable.from_channels(triax_channels(angles_deg=(0, 100, 170, 250)))
    acc, w = rigid_motion(0, 10_000, [LARGEST[2]])
    est = _reduce(asym, sensor_volts(asym, acc, w))
    assert 1e-6 < max(_rel_err(est, acc)) < 1e-3


def test_full_table_spans_and_reports_cond() -> None:
    table = ChannelTable.from_channels(triax_channels())
    red = build_reduction(table)
    assert red.spans and red.rank == 6
    assert 1 <= red.cond < 100
    assert red.matrix_v.shape == (6, 12)


def test_two_triaxes_cannot_span_six_dof() -> None:
    table = ChannelTable.from_channels(triax_channels())
    red = build_reduction(table, excluded=range(6))  # sensors 1 and 2 gone
    assert not red.spans and red.rank == 5
    with pytest.raises(SpanError, match="span only 5 of 6 DOF"):
        require_span(red, table)


def test_uniaxial_vertical_set_is_refused_naming_unobservable_motion() -> None:
    chans = [c for c in triax_channels(angles_deg=(0, 60, 120, 180, 240, 300))
             if c.name.endswith("z")]
    table = ChannelTable.from_channels(chans)
    with pytest.raises(SpanError, match="unobservable motion") as exc:
        require_span(build_reduction(table), table)
    assert "channels:" in str(exc.value)


def test_too_few_channels_refused() -> None:
    table = ChannelTable.from_channels(triax_channels()[:5])
    assert "need at least 6" in build_reduction(table).reason


def test_ill_conditioned_set_is_treated_as_not_spanning() -> None:
    table = ChannelTable.from_channels(triax_channels(radius_m=1e-7))
    red = build_reduction(table, cond_max=1e6)
    assert not red.spans and "condition number" in red.reason


def test_zero_direction_refused() -> None:
    bad = triax_channels()
    bad[2] = m.ChannelInfo(name="s1z", position_m=[0.1, 0, 0], direction=[0, 0, 0],
                           sensitivity_v_per_m_s2=0.1, range_v=10, bits=24)
    with pytest.raises(ChannelTableError, match=r"channels\[2\] \(s1z\)\.direction"):
        ChannelTable.from_channels(bad)


def test_weighted_reduction_prefers_quiet_channels() -> None:
    chans = triax_channels(noise=1e-4)
    noisy = [m.ChannelInfo(**{**{f: getattr(c, f) for f in c.__struct_fields__},
                              "noise_density_m_s2_rthz": 1e-2 if i == 0 else 1e-4})
             for i, c in enumerate(chans)]
    red_w = build_reduction(ChannelTable.from_channels(noisy))
    red_u = build_reduction(ChannelTable.from_channels(chans))
    assert abs(red_w.matrix_m_s2[0, 0]) < 0.05 * abs(red_u.matrix_m_s2[0, 0])


def test_excluded_nan_channel_never_reaches_output() -> None:
    table = ChannelTable.from_channels(triax_channels())
    acc, w = rigid_motion(0, 250, [LARGEST[0]])
    volts = sensor_volts(table, acc, w)
    volts[:, 4] = np.nan
    est = _reduce(table, volts, excluded=(4,))
    assert np.all(np.isfinite(est))
    assert_allclose(est, acc, atol=1e-9)
