"""`pbfwindow layer` and the pictures: outputs written, bad states refused with exit 2."""

import json

import numpy as np
import pytest

from pbfwindow.cli.main import main
from pbfwindow.spreading.layer import analyze_layer
from pbfwindow.spreading.layer.plots import plot_velocity_field

PNG = b"\x89PNG\r\n\x1a\n"


def _spread_state(lattice):
    st = lattice(nx=25, ny=6, z_layers=(0, 3), offset=(20e-6, 20e-6, 20e-6),
                 meta={"roller_x_m": 0.9e-3, "roller_diameter_m": 5e-3, "material": "peek"})
    v = np.zeros((st.n, 3))
    front = st.position_m[:, 0] > 0.7e-3
    v[front, 0] = 0.2
    v[front, 2] = 0.05
    st.velocity_m_s = v
    return st


def test_layer_command_writes_json_and_pictures(lattice, tmp_path, capsys):
    st = _spread_state(lattice)
    path = tmp_path / "state.npz"
    st.save(path)
    out = tmp_path / "out"
    assert main(["layer", str(path), "--out", str(out), "--grid", "3x3"]) == 0
    printed = capsys.readouterr().out
    assert "density" in printed and "Sq" in printed and "packing in depth" in printed
    data = json.loads((out / "layer.json").read_text())
    q = analyze_layer(st, "peek")
    assert data["density_mean_g_cm3"] == pytest.approx(q.density_mean_kg_m3 / 1000, rel=1e-12)
    assert data["material"] == "peek" and len(data["subregions"]) == 9
    assert [p["packing_fraction"] for p in data["packing_z"]] == pytest.approx(q.packing_z, rel=1e-12)
    for key in ("packing_fraction", "tap_density_ratio", "density_sd_g_cm3"):
        assert data[key] is not None
    assert set(data["surface"]) >= {"sa_um", "sq_um", "peak_to_valley_um", "bare_fraction"}
    for name in ("layer_top_view.png", "layer_cross_section.png", "layer_densities.png",
                 "layer_velocity.png", "layer_packing_z.png"):
        assert (out / name).read_bytes()[:8] == PNG
        assert data["figures"]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]      # no temp files left


def test_bad_states_exit_2_and_write_nothing(lattice, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["layer", str(tmp_path / "missing.npz"), "--out", str(out)]) == 2
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    assert main(["layer", str(bad), "--out", str(out)]) == 2
    st = lattice()
    st.complete = False
    part = tmp_path / "partial.npz"
    st.save(part)
    assert main(["layer", str(part), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "partial state" in err and "not a readable npz" in err and "file not found" in err
    lattice().save(tmp_path / "ok.npz")
    assert main(["layer", str(tmp_path / "ok.npz"), "--material", "unobtainium", "--out", str(out)]) == 2
    assert not (out / "layer.json").exists()


def test_velocity_field_picture(lattice, tmp_path):
    st = _spread_state(lattice)
    p = plot_velocity_field(st, roller_x_m=0.9e-3, path=tmp_path / "v.png")
    assert open(p, "rb").read(8) == PNG
