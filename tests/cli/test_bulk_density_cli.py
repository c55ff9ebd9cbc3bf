"""`pbfwindow bulk-density`: the command's wiring, its JSON and bad input (the pour itself is
tested in tests/spreading/test_bulk_density.py; here it is replaced by a known result)."""

import json

import pytest

import pbfwindow.spreading.bulk_density as bd
import pbfwindow.spreading.tap_density as td
from pbfwindow.cli.main import main


def test_bulk_density_command_writes_the_mean_over_seeds(tmp_path, monkeypatch, capsys, fake_bulk_density):
    monkeypatch.setattr(bd, "simulated_bulk_density", fake_bulk_density)
    assert main(["bulk-density", "--material", "peek", "--seeds", "3", "--shear-modulus-Pa", "1e7",
                 "--out", str(tmp_path), "--quiet", "--no-taps"]) == 0
    assert not (tmp_path / "tap_density.json").exists()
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


def _fake_taps(fake_bulk_density):
    """A stand-in tapped_density: the fake poured cup, then densities rising by 10 % to a plateau."""
    def fake(material, seed, settings=None, taps=None, progress=False):
        poured = fake_bulk_density(material, seed, settings)
        tp = td.TapSettings.build(taps)
        rho = [poured.density_kg_m3 * (1.1 - 0.1 * 0.5 ** n) for n in range(1, 11)]
        return td.TapDensityResult(
            material="peek", seed=seed, poured=poured, poured_density_kg_m3=poured.density_kg_m3,
            tapped_density_kg_m3=rho[-1], tapped_density_g_cm3=rho[-1] / 1000, tapped_packing_fraction=rho[-1] / 1300,
            hausner_ratio=rho[-1] / poured.density_kg_m3, tap_density_g_cm3=0.4157, ratio_to_tap=rho[-1] / 415.7,
            taps=10, converged=True, density_per_tap_kg_m3=rho, packing_per_tap=[r / 1300 for r in rho],
            settled_per_tap=[True] * 10, settle_time_per_tap_s=[1e-3] * 10, tap_speed_m_s=tp.tap_speed_m_s, simulated_time_s=0.01, particles_lost=0,
            wall_s=1.0, taps_settings=tp)
    return fake


def test_bulk_density_command_reports_poured_and_tapped(tmp_path, monkeypatch, capsys, fake_bulk_density):
    monkeypatch.setattr(td, "tapped_density", _fake_taps(fake_bulk_density))
    assert main(["bulk-density", "--seeds", "2", "--taps", "40", "--tap-height-mm", "5", "--out", str(tmp_path),
                 "--quiet"]) == 0
    poured = json.loads((tmp_path / "bulk_density.json").read_text())
    tapped = json.loads((tmp_path / "tap_density.json").read_text())
    assert poured["density_kg_m3"] == pytest.approx(705.0) and poured["seeds"] == [0, 1]
    assert tapped["tapped_density_kg_m3"] == pytest.approx(705.0 * (1.1 - 0.1 * 0.5 ** 10))
    assert tapped["hausner_ratio"] == pytest.approx(1.1 - 0.1 * 0.5 ** 10)
    run = tapped["runs"][0]
    assert run["taps_settings"]["max_taps"] == 40 and run["taps_settings"]["tap_height_m"] == pytest.approx(5e-3)
    assert run["tap_speed_m_s"] == pytest.approx((2 * 9.81 * 5e-3) ** 0.5)
    rows = (tmp_path / "tap_density.csv").read_text().splitlines()
    assert rows[0] == "seed,tap,density_kg_m3,packing_fraction" and len(rows) == 1 + 2 * 11
    assert rows[1].startswith("0,0,700")
    assert (tmp_path / "tap_density.png").read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "poured rho_bulk,DEM = 0.7000 g/cm3" in out and "tapped DEM density 0.7754 g/cm3" in out
    assert "Hausner ratio 1.100" in out


@pytest.mark.parametrize("flag, value", [("--taps", "0"), ("--taps", "-2"), ("--tap-height-mm", "0")])
def test_bulk_density_command_refuses_a_bad_tap_count(tmp_path, capsys, flag, value):
    assert main(["bulk-density", flag, value, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0]
