"""The thermal model on a heterogeneous bed (thermal/bed.py): special case, optics, energy, physics."""

import numpy as np
import pytest
from scipy.integrate import quad

from pbfwindow.errors import InputError
from pbfwindow.sintering.melt_pool import section_extents
from pbfwindow.sintering.track import SinteringSettings, simulate_track, track_setup
from pbfwindow.sintering.thermal import Beam, simulate
from pbfwindow.sintering.thermal.bed import CAPACITY_FLOOR, BedField
from pbfwindow.sintering.thermal.mesh import Mesh
from pbfwindow.sintering.thermal.solver import _nodal_sizes
from pbfwindow.sintering.thermal.source import depth_profile

SET = SinteringSettings(track_length_m=1.8e-3)
P, V = 20.0, 3000.0


@pytest.fixture(scope="module")
def setup(peek):
    props, _, _, mesh, _ = track_setup(peek, P, V, SET)
    mp0, r0 = simulate_track(peek, P, V, SET)
    return props, mesh, mp0, r0


def small_mesh():
    return Mesh(x=np.linspace(0, 4e-4, 5), y=np.array([0.0, 1e-4, 3e-4]),
                z=np.array([0.0, 2e-5, 5e-5, 1e-4, 2e-4]), fine_spacing_m=(1e-4, 1e-4, 2e-5))


def test_uniform_field_reproduces_homogeneous_run(peek, setup):
    props, mesh, mp0, r0 = setup
    mp1, r1 = simulate_track(peek, P, V, SET, bed=BedField.uniform(mesh, 1.0 - props.porosity))
    for key in ("width_m", "depth_m", "peak_temperature_C", "haz_m", "length_m"):
        assert getattr(mp1, key) == pytest.approx(getattr(mp0, key), rel=1e-9), key
    np.testing.assert_allclose(r1.T_peak_C, r0.T_peak_C, rtol=1e-9)
    assert r1.energy["delivered_J"] == pytest.approx(r0.energy["delivered_J"], rel=1e-12)


def test_depth_profiles_uniform_and_piecewise_beer_lambert():
    mesh = small_mesh()
    beam = Beam(0.3e-3, 8000.0, 1.0)
    uni = BedField.uniform(mesh, 0.32).depth_profiles(mesh, beam)
    np.testing.assert_allclose(uni, np.broadcast_to(depth_profile(mesh.z, beam), uni.shape), rtol=1e-12)
    # a column whose top interval is half as dense: beta = beta_ref / 2 there, the optical depth
    # carries on continuously below; compare with adaptive quadrature of the hat functions
    s = np.full((4, 2, 4), 0.32)
    s[:, :, 0] = 0.16
    prof = BedField(s, 0.32).depth_profiles(mesh, beam)[0, 0]
    b, z = beam.attenuation_per_m, mesh.z

    def beta(u):
        return 0.5 * b if u < z[1] else b

    def tau(u):
        return 0.5 * b * min(u, z[1]) + b * max(u - z[1], 0.0)

    for k in range(len(z)):
        f = 0.0
        for e in (k - 1, k):
            if 0 <= e < len(z) - 1:
                rising = e == k - 1

                def integrand(u, e=e, rising=rising):
                    hat = (u - z[e]) / (z[e + 1] - z[e])
                    return (hat if rising else 1.0 - hat) * beta(u) * np.exp(-tau(u))

                f += quad(integrand, z[e], z[e + 1], epsabs=1e-14)[0]
        assert prof[k] == pytest.approx(f, rel=1e-6)
    # total absorbed = 1 - exp(-optical depth of the column)
    assert prof.sum() == pytest.approx(1 - np.exp(-tau(z[-1])), rel=1e-9)


def test_node_capacity_is_volume_weighted_mean():
    mesh = small_mesh()
    rng = np.random.default_rng(3)
    s = rng.uniform(0.0, 0.6, (4, 2, 4))
    s[0] = 0.0                                   # an empty slab: floored capacity
    bed = BedField(s, 0.32)
    cap = bed.node_capacity(mesh)
    hx, hy, hz = (np.diff(c) for c in (mesh.x, mesh.y, mesh.z))
    for i, j, k in np.ndindex(*mesh.shape):     # direct (slow) reference
        num = den = 0.0
        for a in (i - 1, i):
            for b in (j - 1, j):
                for c in (k - 1, k):
                    if 0 <= a < 4 and 0 <= b < 2 and 0 <= c < 4:
                        v = hx[a] * hy[b] * hz[c]
                        num += s[a, b, c] * v
                        den += v
        assert cap[i, j, k] == pytest.approx(max(num / den / 0.32, CAPACITY_FLOOR), rel=1e-12)
    assert cap[0].min() == CAPACITY_FLOOR
    np.testing.assert_array_equal(bed.dense_factor(), np.minimum(1.0, s / 0.32))


def test_energy_balance_on_heterogeneous_bed(peek, setup):
    props, mesh, _, _ = setup
    rng = np.random.default_rng(7)
    s_ref = 1.0 - props.porosity
    s = np.clip(rng.normal(s_ref, 0.1, (len(mesh.x) - 1, len(mesh.y) - 1, len(mesh.z) - 1)), 0.0, 0.7)
    bed = BedField(s, s_ref)
    _, res = simulate_track(peek, P, V, SET, bed=bed)
    e = res.energy
    assert abs(e["relative_imbalance"]) < 1e-9
    # stored heat recomputed from the temperatures: c_i h_ref(T) per node
    vol = np.einsum("i,j,k->ijk", *(_nodal_sizes(c) for c in (mesh.x, mesh.y, mesh.z)))
    cap = bed.node_capacity(mesh)
    stored = float(np.sum(cap * (props.enthalpy(res.T_C) - props.enthalpy(res.preheat_C)) * vol))
    assert stored == pytest.approx(e["stored_J"], rel=1e-4)
    # nearly all of A P t is absorbed (the column optical depth is large everywhere)
    assert e["delivered_J"] == pytest.approx(peek.optics.absorptivity * P * 1.8e-3 / (V * 1e-3), rel=0.01)


def _strip_sections(props, mesh, res, inside):
    j0 = int(np.argmin(np.abs(mesh.y)))
    xs = [i for i in range(len(mesh.x)) if inside(mesh.x[i])]
    return np.array([section_extents(mesh.y, mesh.z, res.T_peak_C[i], props.melt_end_C, j0) for i in xs])


def test_sparse_and_bare_strips_deepen_the_pool(peek, setup):
    """Less powder in the layer under the track -> the melt reaches deeper.

    Physics: the local attenuation and heat capacity both scale with the solid content, so
    with half the powder the absorbed energy per unit mass is the same at the surface but
    decays over twice the depth, and the sparser powder conducts less heat away: the pool
    deepens.  Where the layer is bare the beam falls on the powder below the layer: the
    pool is the homogeneous one shifted down by the (bare) layer thickness.
    """
    props, mesh, mp0, r0 = setup
    s_ref = 1.0 - props.porosity
    xm = 0.5 * (mesh.x[1:] + mesh.x[:-1])
    zm = 0.5 * (mesh.z[1:] + mesh.z[:-1])
    strip = (xm > 0.8e-3) & (xm < 1.0e-3)
    bare_depth = mesh.z[np.searchsorted(mesh.z, SET.layer_thickness_m)]   # element edge below t
    inner = lambda x: 0.86e-3 < x < 0.94e-3            # sections well inside the strip
    outer = lambda x: 0.7e-3 < x < 0.72e-3 or 1.1e-3 < x < 1.12e-3
    ref = _strip_sections(props, mesh, r0, inner)
    for frac in (0.5, 0.0):
        s = np.full((len(xm), len(mesh.y) - 1, len(zm)), s_ref)
        s[np.ix_(strip, np.ones(len(mesh.y) - 1, bool), zm < SET.layer_thickness_m)] = frac * s_ref
        mp, res = simulate_track(peek, P, V, SET, bed=BedField(s, s_ref))
        assert abs(res.energy["relative_imbalance"]) < 1e-9
        wd_in = _strip_sections(props, mesh, res, inner)
        wd_out = _strip_sections(props, mesh, res, outer)
        # away from the strip the pool is the homogeneous one
        assert wd_out[:, 1].mean() == pytest.approx(mp0.depth_m, rel=0.02)
        if frac == 0.5:
            assert wd_in[:, 1].min() > 1.3 * ref[:, 1].max()
        else:
            assert wd_in[:, 1].mean() == pytest.approx(bare_depth + ref[:, 1].mean(), rel=0.06)
            assert mp.over_sintering_fraction > 0.2       # d > 2t in the strip
        assert mp.depth_max_m > mp0.depth_max_m and mp.depth_sd_m > 10 * mp0.depth_sd_m


def test_bed_validation(setup):
    props, mesh, _, _ = setup
    with pytest.raises(InputError):
        BedField(np.full((2, 2, 2), 1.2), 0.32)
    with pytest.raises(InputError):
        BedField(np.full((2, 2, 2), 0.3), 0.0)
    with pytest.raises(InputError):
        BedField(np.full((2, 2, 2), 0.3), 0.3).check_mesh(mesh)
    from pbfwindow.sintering.thermal import single_track
    with pytest.raises(InputError):   # reference fraction must match the properties
        simulate(props, single_track(P, V * 1e-3, 1.8e-3), Beam(), mesh, preheat_C=330.0,
                 bed=BedField.uniform(mesh, 0.5))
