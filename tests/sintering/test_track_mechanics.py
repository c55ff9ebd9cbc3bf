"""The stress of the sintering stage's tracks: thermal run -> stress history -> JSON and VTU files."""

import json

import meshio
import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.materials import load_material
from pbfwindow.sintering.mechanics.history import MechanicsSettings
from pbfwindow.sintering.track import run_mechanics_for_track


@pytest.fixture(scope="module")
def peek():
    return load_material("peek")


def test_outputs_written_atomically_and_readable(peek, tmp_path, synthetic_thermal):
    res = synthetic_thermal(peek)
    out = run_mechanics_for_track(peek, 20.0, 3000.0, mech=MechanicsSettings(), out_dir=tmp_path,
                                  name="track", thermal=res, vtu_all_steps=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["track.json", "track.vtu", "track_step00.vtu",
                                                          "track_step01.vtu", "track_step02.vtu"]
    rep = json.loads((tmp_path / "track.json").read_text())
    assert rep["after_cooling"]["max_von_mises_MPa"] == pytest.approx(out["summary"]["max_von_mises_MPa"])
    m = meshio.read(tmp_path / "track.vtu")
    vm = m.cell_data["von_mises_Pa"][0]
    assert m.cell_data["stress_Pa"][0].shape == (len(vm), 9)
    assert np.nanmax(vm * m.cell_data["stress_bearing"][0]) * 1e-6 == pytest.approx(
        out["summary"]["max_von_mises_MPa"], rel=1e-9)
    # z up in the file: the top of the bed is at z = 0, the rest below
    assert m.points[:, 2].max() == pytest.approx(0.0) and m.points[:, 2].min() < 0


def test_bad_history_leaves_no_output(peek, tmp_path, synthetic_thermal):
    res = synthetic_thermal(peek, shape_error=True)
    with pytest.raises(InputError, match="shape"):
        run_mechanics_for_track(peek, 20.0, 3000.0, out_dir=tmp_path, name="track", thermal=res)
    assert list(tmp_path.iterdir()) == []


def test_window_points_run_and_skip(peek, tmp_path, monkeypatch, synthetic_thermal):
    import pbfwindow.sintering.track as cp
    seen = []

    def fake_thermal(material, P, v, s=None, m=None):
        seen.append((P, v))
        return synthetic_thermal(peek)

    monkeypatch.setattr(cp, "thermal_for_mechanics", fake_thermal)
    window = {"contour": {"power_W": 35.82, "speed_mm_s": 3000.0}, "interior": {"energy_density_J_mm2": 0.0181}}
    out = cp.mechanics_for_window(peek, window, out_dir=tmp_path)
    assert seen == [(35.82, 3000.0)] and list(out) == ["contour"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["contour.json", "contour.vtu"]
