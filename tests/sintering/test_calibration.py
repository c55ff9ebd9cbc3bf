"""Calibration recovers the optics from melt pools the model itself produced, and says when it may not hold."""

import json
import warnings

import pytest

from pbfwindow.errors import InputError
from pbfwindow.materials import load_material
from pbfwindow.sintering import track as track_mod
from pbfwindow.sintering.calibration import (GOAL_SCALES, apply_calibration, calibrate, read_reference,
                                             residual_table)
from pbfwindow.sintering.track import (SinteringSettings, beam_of, calibration_warnings, run_sinter,
                                       simulate_track)

# a coarse mesh keeps the many model runs of a fit cheap; the recovery does not depend on it
SETTINGS = SinteringSettings(track_length_m=1.8e-3, mesh=(60e-6, 60e-6, 40e-6))
TRUE = {"attenuation_per_m": 7000.0, "spot_radius_factor": 0.9, "absorptivity": 0.95}


def _rows(**optics):
    peek = load_material("peek")
    rows = []
    for P, v in [(12.0, 3000.0), (20.0, 3000.0), (25.0, 2000.0)]:
        mp, _ = simulate_track(peek, P, v, SETTINGS, **optics)
        rows.append({"power_W": P, "speed_mm_s": v, "width_mm": mp.width_m * 1e3, "depth_mm": mp.depth_m * 1e3,
                     "peak_temperature_C": mp.peak_temperature_C, "haz_mm": mp.haz_m * 1e3})
    return rows


@pytest.fixture(scope="module")
def synthetic():
    return _rows(**TRUE)


def test_recovers_beta_spot_radius_and_absorptivity(synthetic):
    """Started 30 % off in beta and 10 % in r_eff, on another mesh layout than the rows were made on."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # A = 0.95 is physical: no warning
        cal = calibrate(synthetic, "peek", settings=SETTINGS, beta0_per_m=9000.0, spot_radius_factor0=1.0,
                        absorptivity0=1.0, xtol=1e-4)
    assert cal.attenuation_per_m == pytest.approx(7000.0, rel=0.01)
    assert cal.spot_radius_factor == pytest.approx(0.9, rel=0.01)
    assert cal.spot_radius_mm == pytest.approx(0.27, rel=0.01)
    assert cal.absorptivity == pytest.approx(0.95, rel=0.01)
    assert cal.rms_relative_residual < 0.005
    # the rows' HAZ was read at the shipped material's threshold: recovered
    assert cal.haz_outer_C == pytest.approx(load_material("peek").optics.haz_outer_C, abs=0.3)
    assert cal.rows[0].haz_rel_error == pytest.approx(0.0, abs=0.02)
    assert max(cal.max_abs_residual.values()) < 0.01
    # the state it was made in
    assert cal.mesh_m == SETTINGS.mesh
    assert cal.reference_porosity == pytest.approx(1 - 415.7 / 1300.0)
    assert cal.layer_thickness_m == pytest.approx(0.13e-3)
    assert cal.nominal_spot_diameter_mm == pytest.approx(0.6)
    # uncertainty and correlations: a symmetric matrix with a unit diagonal, SDs finite
    c = cal.correlation
    assert [len(r) for r in c] == [3, 3, 3]
    for i in range(3):
        assert c[i][i] == pytest.approx(1.0)
        for j in range(3):
            assert c[i][j] == pytest.approx(c[j][i]) and abs(c[i][j]) <= 1.0 + 1e-9
    assert set(cal.relative_sd) == {"attenuation", "spot_radius", "absorptivity"}
    assert all(0 <= v < 0.05 for v in cal.relative_sd.values())
    json.dumps(cal.model_dump())
    assert residual_table(cal).count("\n") == 2 + 3


def test_residual_scales_keep_an_unreachable_width_off_depth_and_rise(synthetic):
    """Widths no Gaussian source gives (the first pool 10 % wider, the last 10 % narrower at the
    same depth): with the residuals in units of their goals, depth and peak rise stay nearer
    their data than when the three weigh alike (the default)."""
    rows = [dict(r) for r in synthetic]
    rows[0]["width_mm"] *= 1.10
    rows[2]["width_mm"] *= 0.90
    alike = calibrate(rows, "peek", settings=SETTINGS, xtol=1e-4, fit_haz_outer=False, passes=1)
    scaled = calibrate(rows, "peek", settings=SETTINGS, xtol=1e-4, fit_haz_outer=False, passes=1,
                       residual_scales=GOAL_SCALES)
    assert scaled.residual_scales == GOAL_SCALES and alike.residual_scales["width"] == 1.0
    for k in ("depth", "peak_rise"):
        assert scaled.max_abs_residual[k] < 0.7 * alike.max_abs_residual[k], (k, scaled.max_abs_residual,
                                                                              alike.max_abs_residual)
    assert scaled.max_abs_residual["width"] < 0.15      # the width misfit stays where the rows put it
    with pytest.raises(InputError, match="residual_scales"):
        calibrate(rows, "peek", settings=SETTINGS, residual_scales={"width": 0.1})


def test_absorptivity_above_one_is_warned():
    rows = _rows(attenuation_per_m=7000.0, absorptivity=1.15, spot_radius_factor=1.0)
    with pytest.warns(UserWarning, match="outside the physical range"):
        cal = calibrate(rows, "peek", fit=("absorptivity",), settings=SETTINGS, beta0_per_m=7000.0, xtol=1e-4)
    assert cal.absorptivity == pytest.approx(1.15, rel=0.01)
    assert cal.fitted == ["absorptivity"] and "outside" in cal.warning


def test_haz_threshold_recovered(synthetic):
    """The HAZ outer threshold alone, on rows whose HAZ was read at 345 C."""
    from pbfwindow.sintering.calibration import fit_haz_threshold
    peek = load_material("peek")
    rows = [dict(r) for r in synthetic]
    for r in rows:
        mp, _ = simulate_track(peek, r["power_W"], r["speed_mm_s"], SETTINGS.model_copy(update={"haz_outer_C": 345.0}),
                               **TRUE)
        r["haz_mm"] = mp.haz_m * 1e3
    T, sd = fit_haz_threshold(rows, peek, SETTINGS, **TRUE)
    assert T == pytest.approx(345.0, abs=0.2) and sd < 0.5


def test_bad_fit_names():
    with pytest.raises(InputError, match="fit"):
        calibrate([], "peek", fit=("beta",))


def test_source_radius_is_a_shape_parameter_only():
    """r_eff = factor x Phi / 2 shapes the source; E_P keeps the nominal Phi."""
    m = apply_calibration(load_material("peek"), {"attenuation_per_m": 7000.0, "absorptivity": 1.0,
                                                  "spot_radius_factor": 0.9})
    s = SinteringSettings()
    assert beam_of(m, s).spot_radius_m == pytest.approx(0.27e-3)
    assert s.spot_diameter_mm == pytest.approx(0.6)


def test_attenuation_follows_the_solid_fraction():
    """A calibration that records its porosity scales beta by (1 - p) / (1 - p_ref) on another bed."""
    m = apply_calibration(load_material("peek"), {"attenuation_per_m": 7000.0, "absorptivity": 1.0,
                                                  "reference_porosity": 0.68})
    assert beam_of(m, SinteringSettings(porosity=0.68)).attenuation_per_m == pytest.approx(7000.0)
    assert beam_of(m, SinteringSettings(porosity=0.52)).attenuation_per_m == pytest.approx(7000.0 * 1.5)


def test_off_mesh_warning(monkeypatch):
    m = apply_calibration(load_material("peek"), {"attenuation_per_m": 7000.0, "absorptivity": 1.0,
                                                  "mesh_m": [30e-6, 30e-6, 10e-6]})
    assert calibration_warnings(m, SinteringSettings(mesh="converged")) == []
    (w,) = calibration_warnings(m, SinteringSettings(mesh="reference"))
    assert "0.03 x 0.03 x 0.01 mm" in w and "0.03 x 0.03 x 0.05 mm" in w

    class Stop(Exception):
        pass

    def stop(*a, **k):
        raise Stop

    monkeypatch.setattr(track_mod, "sinter_sweep", stop)
    with pytest.warns(UserWarning, match="calibrated on the"), pytest.raises(Stop):
        run_sinter(m, settings=SinteringSettings(mesh="reference"))


def test_shipped_peek_matches_the_default_mesh():
    peek = load_material("peek")
    assert calibration_warnings(peek, SinteringSettings()) == []
    assert peek.optics.reference_porosity == pytest.approx(peek.porosity)


def test_apply_and_bad_files(tmp_path):
    m = apply_calibration(load_material("peek"), {"attenuation_per_m": 5000.0, "absorptivity": 0.8})
    assert (m.optics.attenuation_per_m, m.optics.absorptivity, m.optics.spot_radius_factor) == (5000.0, 0.8, 1.0)
    with pytest.raises(InputError):
        apply_calibration(load_material("peek"), {"attenuation_per_m": "x"})
    bad = tmp_path / "ref.csv"
    bad.write_text("power_W,speed_mm_s,width_mm\n12,3000,0.2\n")
    with pytest.raises(InputError, match="lacks column"):
        read_reference(bad)
    bad.write_text("power_W,speed_mm_s,width_mm,depth_mm,peak_temperature_C\n12,-3000,0.2,0.1,400\n")
    with pytest.raises(InputError, match="speed_mm_s"):
        read_reference(bad)
