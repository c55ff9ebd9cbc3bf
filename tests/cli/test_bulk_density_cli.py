"""`pbfwindow bulk-density`: the command's wiring, its JSON and bad input (the pour itself is
tested in tests/spreading/test_bulk_density.py; here it is replaced by a known result)."""

import json

import pytest

import pbfwindow.spreading.bulk_density as bd
from pbfwindow.cli.main import main


def fake_result(material, seed, settings=None, progress=False):
    st = settings if isinstance(settings, bd.BulkDensitySettings) else bd.BulkDensitySettings(**(settings or {}))
    rho = 700.0 + 10.0 * seed
    return bd.BulkDensityResult(
        material="peek", seed=seed, density_kg_m3=rho, density_g_cm3=rho / 1000, packing_fraction=rho / 1300,
        tap_density_g_cm3=0.4157, ratio_to_tap=rho / 415.7, spheres=2000, bodies=2000, wall_spheres=500,
        mass_in_box_kg=1e-9, box_m=(0, 1, 0, 1, 0, 1), surface_p5_m=1.0, overburden_Pa=1.0, iso60_overburden_Pa=100.0,
        profile_z_m=[0.1, 0.2], profile_packing=[0.5, 0.54], impact_speed_m_s=0.7, time_step_s=1e-8, steps=10,
        simulated_time_s=1e-7, kinetic_energy_per_body_J=0.0, median_speed_m_s=0.0, settled=True,
        particles_lost=0, wall_s=0.1, settings=st)


def test_bulk_density_command_writes_the_mean_over_seeds(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bd, "simulated_bulk_density", fake_result)
    assert main(["bulk-density", "--material", "peek", "--seeds", "3", "--shear-modulus-Pa", "1e7",
                 "--out", str(tmp_path), "--quiet"]) == 0
    data = json.loads((tmp_path / "bulk_density.json").read_text())
    assert data["density_kg_m3"] == pytest.approx(710.0) and data["seeds"] == [0, 1, 2]
    # t_{0.975, 2} x SD 10 / sqrt(3)
    assert data["density_ci95_kg_m3"] == pytest.approx(4.302653 * 10 / 3**0.5, rel=1e-6)
    assert data["runs"][0]["settings"]["shear_modulus_Pa"] == 1e7
    assert (tmp_path / "bulk_density_profile.png").read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "rho_bulk,DEM = 0.7000 g/cm3" in out and "measured tap density 0.4157" in out


def test_bulk_density_command_rejects_a_bad_setting(tmp_path, capsys):
    assert main(["bulk-density", "--shear-modulus-Pa", "-1", "--out", str(tmp_path)]) == 2
    assert "shear_modulus_Pa" in capsys.readouterr().err
