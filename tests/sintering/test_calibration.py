"""Calibration recovers beta (and A) from melt pools the model itself produced."""

import pytest

from pbfwindow.sintering.calibration import apply_calibration, calibrate, read_reference
from pbfwindow.errors import InputError
from pbfwindow.materials import load_material
from pbfwindow.sintering.track import SinteringSettings, simulate_track

# a coarse mesh keeps the many model runs of a fit cheap; the recovery does not depend on it
SETTINGS = SinteringSettings(track_length_m=1.8e-3, mesh=(60e-6, 60e-6, 40e-6))


@pytest.fixture(scope="module")
def synthetic():
    peek = load_material("peek")
    rows = []
    for P, v in [(12.0, 3000.0), (20.0, 3000.0), (25.0, 2000.0)]:
        mp, _ = simulate_track(peek, P, v, SETTINGS, attenuation_per_m=7000.0, absorptivity=0.9)
        rows.append({"power_W": P, "speed_mm_s": v, "width_mm": mp.width_m * 1e3,
                     "depth_mm": mp.depth_m * 1e3, "peak_temperature_C": mp.peak_temperature_C})
    return rows


def test_recovers_beta(synthetic):
    cal = calibrate(synthetic, "peek", settings=SETTINGS, beta0_per_m=10000.0, absorptivity0=0.9,
                    xtol=1e-3)
    assert cal["attenuation_per_m"] == pytest.approx(7000.0, rel=0.01)
    assert cal["rms_relative_residual"] < 0.01


def test_recovers_beta_and_absorptivity(synthetic):
    cal = calibrate(synthetic, "peek", fit_absorptivity=True, settings=SETTINGS, beta0_per_m=9000.0,
                    xtol=1e-3)
    assert cal["attenuation_per_m"] == pytest.approx(7000.0, rel=0.02)
    assert cal["absorptivity"] == pytest.approx(0.9, rel=0.02)
    assert not cal["warning"]


def test_apply_and_bad_files(tmp_path):
    m = apply_calibration(load_material("peek"), {"attenuation_per_m": 5000.0, "absorptivity": 0.8})
    assert (m.optics.attenuation_per_m, m.optics.absorptivity) == (5000.0, 0.8)
    with pytest.raises(InputError):
        apply_calibration(load_material("peek"), {"attenuation_per_m": "x"})
    bad = tmp_path / "ref.csv"
    bad.write_text("power_W,speed_mm_s,width_mm\n12,3000,0.2\n")
    with pytest.raises(InputError, match="lacks column"):
        read_reference(bad)
    bad.write_text("power_W,speed_mm_s,width_mm,depth_mm,peak_temperature_C\n12,-3000,0.2,0.1,400\n")
    with pytest.raises(InputError, match="speed_mm_s"):
        read_reference(bad)
