"""The hand-off of a layer to stage 2 relative to the calibration's state (pbfwindow.coupling.handoff)."""

import pytest

from pbfwindow.coupling.handoff import TAP_DENSITY_SOURCE, effective_porosity, hand_off
from pbfwindow.errors import InputError
from pbfwindow.materials import load_material
from pbfwindow.sintering.calibration import apply_calibration
from pbfwindow.sintering.track import SinteringSettings, simulate_track
from pbfwindow.sintering.window import fit_inverse, fit_melt_pools

COARSE = dict(track_length_m=1.8e-3, mesh=(60e-6, 60e-6, 40e-6))
RHO_REF = 560.0          # a stand-in for the simulated bulk density of the DEM powder (kg/m3)


@pytest.fixture(scope="module")
def peek():
    """PEEK with optics calibrated at the tap-density porosity (0.680), as the shipped one."""
    m = load_material("peek")
    return apply_calibration(m, {"attenuation_per_m": 7500.0, "absorptivity": 1.0, "spot_radius_factor": 0.9,
                                 "reference_porosity": m.porosity})


def test_rule():
    assert effective_porosity(560.0, 560.0, 0.68) == pytest.approx(0.68, abs=1e-15)
    assert effective_porosity(700.0, 560.0, 0.68) == pytest.approx(1 - 1.25 * 0.32)
    with pytest.raises(InputError, match="too dense"):
        effective_porosity(2000.0, 560.0, 0.68)
    with pytest.raises(InputError):
        effective_porosity(-1.0, 560.0, 0.68)


def test_tap_density_stands_in_and_says_so(peek):
    ho = hand_off(peek, 541.0)
    assert ho.reference_density_kg_m3 == pytest.approx(415.7)
    assert ho.reference_density_source == TAP_DENSITY_SOURCE
    # with rho_ref = rho_tap, the relative porosity is the layer's own
    assert ho.effective_porosity == pytest.approx(ho.layer_porosity) == pytest.approx(1 - 541.0 / 1300.0)
    assert ho.solid_fraction_scale == pytest.approx(1.0)
    ho = hand_off(peek, 541.0, RHO_REF, "DEM bulk")
    assert ho.solid_fraction_scale == pytest.approx(0.32 * 1300.0 / RHO_REF, rel=1e-3)
    assert ho.effective_porosity == pytest.approx(1 - 541.0 * ho.solid_fraction_scale / 1300.0)


def test_layer_at_the_reference_density_is_the_calibrated_bed(peek):
    """Exactly at rho_ref: porosity phi_ref, the calibrated beta, the same melt pool to round-off."""
    ho = hand_off(peek, RHO_REF, RHO_REF)
    assert ho.effective_porosity == pytest.approx(peek.porosity, abs=1e-14)
    ref, _ = simulate_track(peek, 20.0, 3000.0, SinteringSettings(**COARSE))
    got, _ = simulate_track(peek, 20.0, 3000.0, SinteringSettings(**COARSE, porosity=ho.effective_porosity))
    for a, b in ((got.depth_m, ref.depth_m), (got.width_m, ref.width_m),
                 (got.peak_temperature_C, ref.peak_temperature_C)):
        assert a == pytest.approx(b, rel=1e-9)


def test_denser_layer_moves_the_window_up(peek):
    """20 % denser than rho_ref: beta follows the solid fraction, so the energy is absorbed nearer
    the surface, into 20 % more mass per volume.  The surface rise (~ A beta E / rho c) stays, the
    depth of an isotherm (~ 1 / beta) shrinks: d = 1.5 t needs a higher E_P, where the pool runs
    hotter, so the interior point moves towards the decomposition limit."""
    t = 0.13
    E = {}
    T = {}
    for name, rho in (("reference", RHO_REF), ("denser", 1.2 * RHO_REF)):
        s = SinteringSettings(**COARSE, porosity=hand_off(peek, rho, RHO_REF).effective_porosity)
        rows = []
        for P, v in ((12.0, 3000.0), (20.0, 3000.0), (25.0, 2000.0)):
            mp, _ = simulate_track(peek, P, v, s)
            rows.append({"power_W": P, "speed_mm_s": v, "width_mm": mp.width_m * 1e3,
                         "depth_mm": mp.depth_m * 1e3, "peak_temperature_C": mp.peak_temperature_C})
        fits = fit_melt_pools(rows)
        E[name] = fit_inverse(fits["depth_mm"], 1.5 * t)
        T[name] = fits["peak_temperature_C"].a * E[name] + fits["peak_temperature_C"].b
    assert E["denser"] > 1.1 * E["reference"]
    assert T["denser"] > T["reference"] + 10.0
