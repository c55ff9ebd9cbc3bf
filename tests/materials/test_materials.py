"""The material library: METHOD 1.3 values from data files, user files, validation."""

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.materials import list_materials, load_material
from pbfwindow.sintering.thermal import BedProperties


def test_peek_has_method_values():
    m = load_material("peek")
    assert m.solid.density_kg_m3 == 1300 and m.solid.elastic_modulus_Pa == 3.6e9
    assert m.solid.poisson_ratio == 0.38 and m.solid.yield_stress_Pa == 107e6
    assert m.thermal.conductivity_W_mK == 0.29 and m.thermal.specific_heat_J_kgK == 2180
    assert (m.thermal.glass_transition_C, m.thermal.melt_onset_C, m.thermal.melt_end_C,
            m.thermal.decomposition_C) == (213.3, 351.0, 383.5, 588.07)
    assert (m.thermal.emissivity, m.thermal.convection_W_m2K) == (0.8, 15.0)
    assert m.powder.preheat_C == 330 and m.powder.tap_density_kg_m3 == 415.7
    assert m.porosity == pytest.approx(0.68, abs=0.001)
    assert m.ssr_C == (383.5, 588.07)
    assert {"peek", "peek-cf30", "peek-cf50"} <= set(list_materials())


def test_transition_powder_mushy_dense():
    m = load_material("peek")
    p = BedProperties.from_material(m)
    k_s = 0.29
    assert p.conductivity(300.0, 0.0) == pytest.approx(k_s * (1 - m.porosity))
    assert p.conductivity(300.0, 1.0) == pytest.approx(k_s)        # consolidated stays dense
    assert p.conductivity(360.0, 0.5) == pytest.approx(k_s * (1 - m.porosity * 0.5))
    # heat capacity per original volume stays rho_powder c_p (mass conservation)
    dh = p.enthalpy(400.0) - p.enthalpy(330.0)
    assert dh == pytest.approx(415.7 * 2180.0 * 70.0, rel=1e-9)
    assert p.temperature(p.enthalpy(512.3)) == pytest.approx(512.3, abs=1e-9)


def test_with_porosity():
    m = load_material("peek").with_porosity(0.5)
    assert m.powder.tap_density_kg_m3 == pytest.approx(650.0)
    with pytest.raises(InputError):
        load_material("peek").with_porosity(1.0)


def _user(tmp_path, old, new):
    from importlib import resources
    text = (resources.files("pbfwindow.materials") / "data" / "peek.toml").read_text()
    assert old in text
    f = tmp_path / "user.toml"
    f.write_text(text.replace(old, new))
    return f


def test_user_material_file(tmp_path):
    f = _user(tmp_path, 'key = "peek"', 'key = "pa12"')
    assert load_material(f).key == "pa12"


@pytest.mark.parametrize("old,new,needle", [
    ("melt_end_C = 383.5", "melt_end_C = 340.0", "melt_onset_C < melt_end_C"),
    ("tap_density_kg_m3 = 415.7", "tap_density_kg_m3 = 1400.0", "tap_density"),
    ("poisson_ratio = 0.38\nyield", "poisson_ratio = 0.6\nyield", "poisson_ratio"),
    ("emissivity = 0.8", "emissivity = 1.8", "emissivity"),
    ("conductivity_W_mK = 0.29", "conductivity_W_mK = -0.29", "conductivity"),
    ("preheat_C = 330.0", "preheat_C = 'hot'", "preheat_C"),
])
def test_invalid_user_material(tmp_path, old, new, needle):
    with pytest.raises(InputError, match=needle):
        load_material(_user(tmp_path, old, new))


def test_not_toml_and_unknown(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("key = [unclosed")
    with pytest.raises(InputError, match="not valid TOML"):
        load_material(bad)
    with pytest.raises(InputError, match="must be one of"):
        load_material("nylon-9000")


def test_tables_accepted():
    from pbfwindow.materials import Table
    t = Table(temperature_C=[20.0, 400.0], value=[1000.0, 3000.0])
    assert t(210.0) == pytest.approx(2000.0)
    assert np.all(t(np.array([0.0, 1000.0])) == [1000.0, 3000.0])
