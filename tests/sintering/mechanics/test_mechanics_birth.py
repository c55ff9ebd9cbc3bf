"""Element birth: material born later starts stress-free at its reference temperature."""

import numpy as np

from pbfwindow.sintering.mechanics import solve_history

E, NU, ALPHA = 3.6e9, 0.38, 5.0e-5   # as conftest.const_props


def _axial_support(m, lateral=False):
    nx, ny, nz = m.shape
    f = np.zeros((nx, ny, nz, 3), dtype=bool)
    f[0, :, :, 0] = f[-1, :, :, 0] = True
    f[:, 0, :, 1] = True
    f[:, :, 0, 2] = True
    if lateral:                                  # uniaxial strain: every lateral face on rollers
        f[:, -1, :, 1] = f[:, :, -1, 2] = True
    return f.reshape(-1)


def test_bar_half_born_later_carries_only_the_later_cooling(const_props, box_mesh):
    """Bar held axially, lateral faces on rollers (uniaxial strain: exact in 1D).

    Step 0: half A is solid (born at 350 C, now 340 C), half B soft: A shrinks
    against soft B, sigma_xx ~ 0.  Step 1: B is born at 350 C, both at 300 C.
    With K3 = 3 lambda + 2 mu, M = lambda + 2 mu and equal halves:
    sigma = M e_A - K3 a dT_A = M e_B - K3 a dT_B, e_A + e_B = 0
    -> sigma_xx = -K3 a (dT_A + dT_B) / 2, dT_A = 300 - 340 (since step 0),
    dT_B = 300 - 350 (since birth).  The total formulation would give -K3 a (300 - 350).
    """
    m = box_mesh(2e-3, 0.2e-3, 0.2e-3, 10, 2, 2)
    ex = 0.5 * (m.x[1:] + m.x[:-1])
    half_a = np.repeat(ex < 1e-3, 4)                # 2 x 2 elements per x slice
    both = np.ones(m.n_elements, dtype=bool)
    T0, T1 = np.full(m.shape, 340.0), np.full(m.shape, 300.0)
    s0, s1 = solve_history(m, const_props, [T0, T1], [half_a, both], 350.0,
                           boundary=_axial_support(m, lateral=True), soft_ratio=1e-9)
    lam, mu = const_props.lame
    K3 = 3 * lam + 2 * mu
    assert np.abs(s0.stress_Pa[half_a, 0]).max() < 1e-6 * K3 * ALPHA * 10.0
    sigma = -K3 * ALPHA * ((300.0 - 340.0) + (300.0 - 350.0)) / 2
    np.testing.assert_allclose(s1.stress_Pa[:, 0], sigma, rtol=1e-6)
    assert abs(sigma + K3 * ALPHA * (300.0 - 350.0)) > 0.05 * abs(sigma)
    assert s1.equilibrium_residual < 1e-6


def test_remelted_element_releases_its_stress(const_props, box_mesh):
    m = box_mesh(2e-3, 0.2e-3, 0.2e-3, 10, 2, 2)
    both = np.ones(m.n_elements, dtype=bool)
    none = np.zeros(m.n_elements, dtype=bool)
    T = np.full(m.shape, 300.0)
    s0, s1 = solve_history(m, const_props, [T, T], [both, none], 350.0, boundary=_axial_support(m))
    np.testing.assert_allclose(s0.stress_Pa[:, 0], -E * ALPHA * (300.0 - 350.0), rtol=1e-8)
    assert np.abs(s1.stress_Pa).max() < 1e-5 * abs(s0.stress_Pa[:, 0]).max()


def test_reference_temperature_per_element(const_props, box_mesh):
    """Uniaxial strain bar, T_ref varying along x: sigma_xx = -K3 alpha mean(T - T_ref)."""
    m = box_mesh(2e-3, 0.2e-3, 0.2e-3, 8, 2, 2)
    ex = 0.5 * (m.x[1:] + m.x[:-1])
    t_ref = np.repeat(340.0 + 20.0 * ex / 2e-3, 4)   # 2 x 2 elements per x slice
    st = solve_history(m, const_props, [np.full(m.shape, 300.0)], [np.ones(m.n_elements, bool)], t_ref,
                       boundary=_axial_support(m, lateral=True))[0]
    lam, mu = const_props.lame
    sigma = -(3 * lam + 2 * mu) * ALPHA * np.mean(300.0 - t_ref)
    np.testing.assert_allclose(st.stress_Pa[:, 0], sigma, rtol=1e-7)
