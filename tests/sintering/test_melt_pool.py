"""Sub-mesh isotherm positions and the melt pool figures on fields with known answers."""

import numpy as np
import pytest

from pbfwindow.sintering.melt_pool import _run_extent, section_extents


def test_run_extent_interpolates_between_nodes():
    x = np.linspace(-1, 1, 11)        # spacing 0.2
    f = 1.0 - x**2                    # level 0.5 crossed at +-sqrt(0.5) = 0.7071
    lo, hi, trunc = _run_extent(x, f, 0.5, 5)
    # linear interpolation between nodes 0.6 (0.64) and 0.8 (0.36): 0.6 + 0.14/0.28*0.2 = 0.7
    assert hi == pytest.approx(0.7, abs=1e-12) and lo == pytest.approx(-0.7, abs=1e-12)
    assert not trunc


def test_section_extents_linear_field_exact():
    """For a field linear between nodes the interpolated isotherm is exact, off the nodes."""
    y = np.linspace(-0.5e-3, 0.5e-3, 21)   # 50 um
    z = np.linspace(0.0, 0.4e-3, 9)        # 50 um
    Y, Z = np.meshgrid(y, z, indexing="ij")
    F = 500.0 - 4e5 * np.abs(Y) - 8e5 * Z  # cone: width 2*(500-383.5)/4e5 at z = 0
    w, d = section_extents(y, z, F, 383.5, 10)
    assert w == pytest.approx(2 * 116.5 / 4e5, rel=1e-9)
    assert d == pytest.approx(116.5 / 8e5, rel=1e-9)
    assert w / (y[1] - y[0]) % 1 != 0  # not a whole number of elements
