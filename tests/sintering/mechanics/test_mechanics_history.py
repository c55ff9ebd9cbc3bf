"""Thermal result -> stress history -> summary, on a small synthetic track."""

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.materials import load_material
from pbfwindow.sintering.mechanics import ElasticProperties
from pbfwindow.sintering.mechanics.history import MechanicsSettings, mechanics_from_thermal


@pytest.fixture(scope="module")
def peek():
    return load_material("peek")


def test_history_births_and_summary(peek, synthetic_thermal):
    res = synthetic_thermal(peek)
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


def test_cooling_to_room_temperature_adds_no_stress_to_a_free_bead(peek, synthetic_thermal):
    """Uniform cooling of a part resting in soft powder is a free shrink (Tg crossing included)."""
    res = synthetic_thermal(peek)
    a = mechanics_from_thermal(res, peek, MechanicsSettings())
    b = mechanics_from_thermal(res, peek, MechanicsSettings(cooled_C=20.0))
    assert b.summaries[-1]["max_von_mises_MPa"] == pytest.approx(a.summaries[-1]["max_von_mises_MPa"], rel=2e-3)
    assert b.summaries[-1]["max_displacement_um"] > 2 * a.summaries[-1]["max_displacement_um"]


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
