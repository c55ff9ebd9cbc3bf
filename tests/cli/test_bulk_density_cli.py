"""`pbfwindow bulk-density`: the command's wiring, its JSON and bad input (the pour itself is
tested in tests/spreading/test_bulk_density.py; here it is replaced by a known result)."""

import json

import pytest

import pbfwindow.spreading.bulk_density as bd
from pbfwindow.cli.main import main


def test_bulk_density_command_writes_the_mean_over_seeds(tmp_path, monkeypatch, capsys, fake_bulk_density):
    monkeypatch.setattr(bd, "simulated_bulk_density", fake_bulk_density)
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
