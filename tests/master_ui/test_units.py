import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.master_ui.core import units


def test_mg_and_mrad_round_trip():
    assert units.to_operator("x", 9.80665e-3) == pytest.approx(1.0)
    assert units.to_operator("rz", 1.0) == pytest.approx(1000.0)
    assert units.from_operator("y", 90.0) == pytest.approx(90 * 9.80665e-3)
    assert units.unit_of("z") == "mg" and units.unit_of("rx") == "mrad/s^2"


def test_accel6_to_operator_scales_each_column():
    a = np.array([[9.80665e-3, 2 * 9.80665e-3, 0.0, 1e-3, 0.5, -2.0]])
    assert_allclose(units.accel6_to_operator(a), [[1.0, 2.0, 0.0, 1.0, 500.0, -2000.0]])


def test_unknown_axis_names_the_allowed_ones():
    with pytest.raises(ValueError, match="x, y, z, rx, ry, rz"):
        units.unit_of("q")
