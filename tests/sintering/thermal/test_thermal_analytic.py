"""FEM against the closed-form moving Gaussian + Beer-Lambert source (constant properties)."""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from pbfwindow.sintering.thermal import Beam, simulate, single_track
from pbfwindow.sintering.thermal.analytic import temperature_rise
from pbfwindow.sintering.thermal.mesh import Mesh, graded_axis

P, V, R, BETA, L = 10.0, 0.5, 0.3e-3, 6000.0, 1.8e-3


@pytest.fixture(scope="module")
def run(constant_props):
    x = graded_axis(-0.45e-3, L + 0.45e-3, 30e-6, -1.0e-3, L + 1.0e-3)
    y = graded_axis(-0.45e-3, 0.45e-3, 30e-6, -1.0e-3, 1.0e-3)
    z = graded_axis(0.0, 0.5e-3, 20e-6, 0.0, 1.5e-3)
    mesh = Mesh(x, y, z, (30e-6, 30e-6, 20e-6))
    res = simulate(constant_props, single_track(P, V, L), Beam(R, BETA, 1.0), mesh,
                   preheat_C=330.0, dwell_max_s=0.0, dT_tol_K=5.0)
    kw = dict(power_W=P, speed_m_s=V, spot_radius_m=R, attenuation_per_m=BETA, absorptivity=1.0,
              conductivity_W_mK=2.0 * (1 - constant_props.porosity),
              volumetric_heat_J_m3K=constant_props.rho_powder_kg_m3 * 2180.0)
    return res, kw


@pytest.mark.parametrize("depth", [0.0, 0.1e-3, 0.2e-3])
def test_field_matches_analytic(run, depth):
    res, kw = run
    x, y, z = res.mesh.x, res.mesh.y, res.mesh.z
    i, j, k = np.argmin(abs(x - 0.9e-3)), np.argmin(abs(y)), np.argmin(abs(z - depth))
    fem = res.T_C[i, j, k] - 330.0
    ana = temperature_rise(x[i], y[j], z[k], res.end_time_s, **kw)
    assert fem == pytest.approx(ana, rel=3.5e-3)      # 0.17-0.31 % measured


@pytest.mark.parametrize("depth", [0.0, 0.1e-3])
def test_peak_rise_within_half_a_percent(run, depth):
    res, kw = run
    x, y, z = res.mesh.x, res.mesh.y, res.mesh.z
    i, j, k = np.argmin(abs(x - 0.9e-3)), np.argmin(abs(y)), np.argmin(abs(z - depth))
    t_pass = x[i] / V
    opt = minimize_scalar(lambda t: -temperature_rise(x[i], y[j], z[k], t, **kw),
                          bounds=(t_pass - 0.5e-3, min(t_pass + 1.5e-3, res.end_time_s)), method="bounded",
                          options={"xatol": 1e-7})
    ana_peak = -opt.fun
    fem_peak = res.T_peak_C[i, j, k] - 330.0
    assert fem_peak == pytest.approx(ana_peak, rel=5e-3)      # 0.26-0.44 % measured
    # and the comparison is not trivially loose: conduction matters in this case, the FEM
    # peak lies much nearer the conducting solution than the adiabatic one (k -> 0)
    adiabatic = temperature_rise(x[i], y[j], z[k], res.end_time_s, **dict(kw, conductivity_W_mK=1e-9))
    assert abs(fem_peak - ana_peak) < 0.5 * abs(adiabatic - ana_peak)


def test_analytic_adiabatic_limit():
    """With vanishing conduction the surface peak is the deposited energy / rho c."""
    kw = dict(power_W=12.0, speed_m_s=3.0, spot_radius_m=R, attenuation_per_m=8000.0, absorptivity=1.0,
              conductivity_W_mK=1e-9, volumetric_heat_J_m3K=9.0e5)
    exact = 1.0 * 8000.0 * 12.0 * np.sqrt(2 / np.pi) / (R * 3.0) / 9.0e5
    assert temperature_rise(1.2e-3, 0.0, 0.0, 1.0e-3, **kw) == pytest.approx(exact, rel=1e-4)
