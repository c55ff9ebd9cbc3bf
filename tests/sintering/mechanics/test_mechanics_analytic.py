"""Analytic thermo-elastic solutions (verification of the stress model)."""

import numpy as np
import pytest

from pbfwindow.sintering.mechanics import ElasticProperties, solve_history

E, NU, ALPHA = 3.6e9, 0.38, 5.0e-5   # as conftest.const_props


def _all(mesh):
    return np.ones(mesh.n_elements, dtype=bool)


def test_free_uniform_heating_is_stress_free(const_props, box_mesh):
    m = box_mesh(1e-3, 0.5e-3, 0.3e-3, 10, 5, 4, graded=True)
    dT = 50.0
    st = solve_history(m, const_props, [np.full(m.shape, 150.0)], [_all(m)], 100.0, boundary="free")[0]
    scale = E * ALPHA * dT / (1 - 2 * NU)
    assert np.abs(st.stress_Pa).max() < 1e-9 * scale
    # displacement relative to the pinned corner (x=0, y=0, bottom) is alpha dT (p - p0)
    p = m.points()
    p0 = np.array([0.0, 0.0, m.z[-1]])
    np.testing.assert_allclose(st.displacement_m, ALPHA * dT * (p - p0), atol=1e-9 * ALPHA * dT * 1e-3)
    np.testing.assert_allclose(st.strain[:, :3], ALPHA * dT, rtol=1e-9)
    assert st.solve.iterations >= 1 and st.equilibrium_residual < 1e-7


def _bar_support(m, lateral_free=True):
    nx, ny, nz = m.shape
    f = np.zeros((nx, ny, nz, 3), dtype=bool)
    f[0, :, :, 0] = f[-1, :, :, 0] = True      # ends held axially
    f[:, 0, :, 1] = True                      # symmetry planes: rollers
    f[:, :, 0, 2] = True
    if not lateral_free:
        f[:, -1, :, 1] = f[:, :, -1, 2] = True
    return f.reshape(-1)


def test_constrained_bar_sigma_is_minus_E_alpha_dT(const_props, box_mesh):
    m = box_mesh(2e-3, 0.3e-3, 0.3e-3, 12, 3, 3, graded=True)
    dT = 40.0
    st = solve_history(m, const_props, [np.full(m.shape, 60.0 + dT)], [_all(m)], 60.0,
                       boundary=_bar_support(m))[0]
    np.testing.assert_allclose(st.stress_Pa[:, 0], -E * ALPHA * dT, rtol=1e-8)
    assert np.abs(st.stress_Pa[:, 1:]).max() < 1e-8 * E * ALPHA * dT
    np.testing.assert_allclose(st.von_mises_Pa, E * ALPHA * dT, rtol=1e-8)


def test_fully_constrained_block_is_hydrostatic(const_props, box_mesh):
    m = box_mesh(1e-3, 1e-3, 1e-3, 4, 4, 4)
    dT = -25.0
    st = solve_history(m, const_props, [np.full(m.shape, 300.0 + dT)], [_all(m)], 300.0,
                       boundary=_bar_support(m, lateral_free=False))[0]
    np.testing.assert_allclose(st.stress_Pa[:, :3], -E * ALPHA * dT / (1 - 2 * NU), rtol=1e-8)


def test_bar_across_glass_transition_uses_the_alpha_integral(box_mesh):
    """alpha jumps at Tg: sigma = -E int alpha dT, not -E alpha(T) dT."""
    props = ElasticProperties(E, NU, 107e6, np.array([213.3, 213.4]), np.array([4.7e-5, 9.4e-5]))
    m = box_mesh(2e-3, 0.3e-3, 0.3e-3, 8, 2, 2)
    T0, T1 = 150.0, 300.0
    # exact integral of the piecewise-linear table
    strain = 4.7e-5 * (213.3 - T0) + 0.5 * (4.7e-5 + 9.4e-5) * 0.1 + 9.4e-5 * (T1 - 213.4)
    st = solve_history(m, props, [np.full(m.shape, T1)], [_all(m)], T0, boundary=_bar_support(m))[0]
    np.testing.assert_allclose(st.stress_Pa[:, 0], -E * strain, rtol=1e-6)


def test_plate_with_linear_gradient_bends_with_analytic_curvature(const_props, box_mesh):
    """Free plate, T linear through the thickness: curvature alpha dT / H, no stress."""
    L, H = 2e-3, 0.2e-3
    m = box_mesh(L, L, H, 20, 20, 4)
    dT = 30.0                                  # bottom (depth H) hotter by dT
    T = 200.0 + dT * (m.points()[:, 2] / H)
    st = solve_history(m, const_props, [T], [_all(m)], 200.0, boundary="free")[0]
    kappa = ALPHA * dT / H
    nx, ny, nz = m.shape
    top = m.points().reshape(nx, ny, nz, 3)[:, :, 0].reshape(-1, 3)
    uz = st.displacement_m.reshape(nx, ny, nz, 3)[:, :, 0, 2].ravel()
    X, Y = top[:, 0] - L / 2, top[:, 1] - L / 2
    M = np.column_stack([np.ones_like(X), X, Y, X * X, Y * Y, X * Y])
    c, *_ = np.linalg.lstsq(M, uz, rcond=None)
    # u_z (depth, down) = -kappa (x^2 + y^2) / 2 + ...: the hotter bottom stretches, the edges rise
    assert c[3] == pytest.approx(-kappa / 2, rel=0.02)
    assert c[4] == pytest.approx(-kappa / 2, rel=0.02)
    # compatible thermal strain: stress far below the constrained value E alpha dT
    assert np.abs(st.stress_Pa).max() < 0.05 * E * ALPHA * dT
    # the distortion measure sees the bending
    assert np.linalg.norm(st.distortion_m, axis=1).max() > 0.5 * kappa * (L / 2) ** 2 / 2
