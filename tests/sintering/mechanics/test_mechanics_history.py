"""Thermal result -> stress history -> summary and VTU, on a small synthetic track."""

import json

import meshio
import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.materials import load_material
from pbfwindow.sintering.mechanics import ElasticProperties
from pbfwindow.sintering.mechanics.history import (
    MechanicsSettings,
    mechanics_from_thermal,
    run_mechanics_for_track,
)
from pbfwindow.sintering.thermal import Beam, BedProperties, single_track
from pbfwindow.sintering.thermal.mesh import Mesh
from pbfwindow.sintering.thermal.solver import ThermalResult


@pytest.fixture(scope="module")
def peek():
    return load_material("peek")


def synthetic_result(peek, shape_error=False):
    """A consolidated bead whose left half solidified before the end of the run."""
    x = np.arange(0.0, 0.9e-3 + 1e-12, 30e-6)
    y = np.arange(0.0, 0.45e-3 + 1e-12, 30e-6)
    z = np.arange(0.0, 0.2e-3 + 1e-12, 25e-6)
    mesh = Mesh(x=x, y=y, z=z, fine_spacing_m=(30e-6, 30e-6, 25e-6))
    X, Y, Z = np.meshgrid(x, y, z, indexing="ij")
    bead = (X > 0.15e-3) & (X < 0.75e-3) & (np.abs(Y - 0.225e-3) < 0.1e-3) & (Z < 0.08e-3)
    phi = bead.astype(float)
    hot = 330.0 + 70.0 * np.exp(-((Y - 0.225e-3) ** 2 + Z ** 2) / (0.12e-3) ** 2)
    end = np.where(X < 0.45e-3, 330.0 + 0.25 * (hot - 330.0), hot - 10.0)   # left half below 351 C
    snaps = {1e-4: np.where(bead, 420.0, hot)}
    if shape_error:
        snaps = {1e-4: np.zeros((3, 3, 3))}
    props = BedProperties.from_material(peek)
    return ThermalResult(mesh=mesh, path=single_track(20.0, 3.0, 0.6e-3), beam=Beam(0.3e-3, 8608.0, 1.0),
                         props=props, preheat_C=330.0, T_C=end, T_peak_C=np.maximum(end, 420.0 * bead),
                         consolidation=phi, steps=1, rejected_steps=0, end_time_s=2e-4, wall_s=0.0,
                         energy={}, snapshots=snaps)


def test_history_births_and_summary(peek):
    res = synthetic_result(peek)
    tm = mechanics_from_thermal(res, peek, MechanicsSettings())
    n_active = [int(s.active.sum()) for s in tm.states]
    assert len(tm.states) == 3                          # snapshot, end of run, cooled
    assert n_active[0] == 0                             # all melt: nothing bears stress
    assert 0 < n_active[1] < n_active[2]                # left half first, then all
    fin = tm.summaries[-1]
    assert fin["stress_bearing_elements"] == n_active[2]
    assert fin["max_von_mises_MPa"] > 0.1               # born at different times -> residual stress
    assert fin["yield_ratio"] == pytest.approx(fin["max_von_mises_MPa"] * 1e6 / 107e6, rel=1e-12)
    assert fin["max_distortion_um"] > 0.0 and fin["equilibrium_residual"] < 1e-6
    assert fin["born_in_cooled_step"] == n_active[2] - n_active[1]
    assert len(tm.warnings) == 1 and "truncated" in tm.warnings[0]   # half the bead born at the end
    # the cropped domain is a box of the thermal mesh around the bead
    assert tm.mesh.n_nodes < res.mesh.n_nodes
    assert np.isin(tm.mesh.x, res.mesh.x).all()
    # cropping changes the answer by O(soft_ratio) only
    full = mechanics_from_thermal(res, peek, MechanicsSettings(crop_margin_elements=None))
    assert full.summaries[-1]["max_von_mises_MPa"] == pytest.approx(fin["max_von_mises_MPa"], rel=1e-3)


def test_cooling_to_room_temperature_adds_no_stress_to_a_free_bead(peek):
    """Uniform cooling of a part resting in soft powder is a free shrink (Tg crossing included)."""
    res = synthetic_result(peek)
    a = mechanics_from_thermal(res, peek, MechanicsSettings())
    b = mechanics_from_thermal(res, peek, MechanicsSettings(cooled_C=20.0))
    assert b.summaries[-1]["max_von_mises_MPa"] == pytest.approx(a.summaries[-1]["max_von_mises_MPa"], rel=2e-3)
    assert b.summaries[-1]["max_displacement_um"] > 2 * a.summaries[-1]["max_displacement_um"]


def test_outputs_written_atomically_and_readable(peek, tmp_path):
    res = synthetic_result(peek)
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


def test_bad_history_leaves_no_output(peek, tmp_path):
    res = synthetic_result(peek, shape_error=True)
    with pytest.raises(InputError, match="shape"):
        run_mechanics_for_track(peek, 20.0, 3000.0, out_dir=tmp_path, name="track", thermal=res)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("nu", [0.5, -1.0, 0.7, float("nan")])
def test_poisson_ratio_outside_range_is_refused(nu):
    with pytest.raises(InputError, match="poisson_ratio"):
        ElasticProperties(3.6e9, nu, 107e6, np.array([0.0]), np.array([5e-5]))


@pytest.mark.parametrize("E", [0.0, -3.6e9, float("inf")])
def test_non_positive_modulus_is_refused(E):
    with pytest.raises(InputError, match="elastic_modulus_Pa"):
        ElasticProperties(E, 0.38, 107e6, np.array([0.0]), np.array([5e-5]))


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="boundary"):
        MechanicsSettings(boundary="glued")
    with pytest.raises(InputError, match="soft_ratio"):
        MechanicsSettings(soft_ratio=0.0)
    with pytest.raises(InputError, match="cooling"):
        MechanicsSettings(cooling_ms=(-1.0,))


def test_temperature_field_must_match_the_mesh(const_props, box_mesh):

    from pbfwindow.sintering.mechanics import solve_history
    m = box_mesh(1e-3, 1e-3, 1e-3, 3, 3, 3)
    with pytest.raises(InputError, match="must match the mesh"):
        solve_history(m, const_props, [np.zeros((3, 3, 3))], [np.ones(m.n_elements, bool)], 20.0)
    with pytest.raises(InputError, match="active mask"):
        solve_history(m, const_props, [np.zeros(m.shape)], [np.ones(5, bool)], 20.0)


def test_window_points_run_and_skip(peek, tmp_path, monkeypatch):
    import pbfwindow.sintering.mechanics.history as cp
    seen = []

    def fake_thermal(material, P, v, s=None, m=None):
        seen.append((P, v))
        return synthetic_result(peek)

    monkeypatch.setattr(cp, "thermal_for_mechanics", fake_thermal)
    window = {"contour": {"power_W": 35.82, "speed_mm_s": 3000.0}, "interior": {"energy_density_J_mm2": 0.0181}}
    out = cp.mechanics_for_window(peek, window, out_dir=tmp_path)
    assert seen == [(35.82, 3000.0)] and list(out) == ["contour"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["contour.json", "contour.vtu"]
