"""Simulated poured bulk density: the strike-off / mass counting on known packings, the cup
wall's contact parameters, and a small real pour."""

import math

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.spreading.bulk_density import (DRAG_FREE_POUR, BulkDensitySettings, _par_with_cup_wall, measure_box,
                                              packing_profile, simulated_bulk_density)
from pbfwindow.spreading.dem import load_dem, pair_table
from pbfwindow.spreading.dem.law import DEFAULT_LAW

R = 20e-6


def simple_cubic(n, r=R, period_y=None):
    a = 2 * r
    i = np.arange(n)
    g = np.stack(np.meshgrid(i, i, i, indexing="ij"), -1).reshape(-1, 3)
    return (g + 0.5) * a


def fcc(n, r=R):
    a = 2 * math.sqrt(2) * r                   # touching along the face diagonals
    i = np.arange(n)
    cells = np.stack(np.meshgrid(i, i, i, indexing="ij"), -1).reshape(-1, 1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    return ((cells + basis).reshape(-1, 3)) * a, a


@pytest.mark.parametrize("offset", [0.0, 0.37, 0.81])
def test_simple_cubic_lattice_gives_pi_over_6_whatever_the_box_cuts(offset):
    """Whole lattice periods in x and y (at any offset: the side faces cut spheres), and in z
    from a plane of centres to a plane where spheres touch (4.5 periods): pi/6 exactly, by
    the profile's symmetry.  Counting centres would give 5 planes in 4.5 periods instead."""
    pos = simple_cubic(10)
    rho = 1300.0
    a = 2 * R
    lo = (2 + offset) * a
    z0 = 2.5 * a                                              # a plane of centres
    box = (lo, lo + 5 * a, lo + 0.3 * a, lo + 5.3 * a, z0, z0 + 4.5 * a)
    m, phi = measure_box(pos, np.full(len(pos), R), np.full(len(pos), rho), np.zeros(len(pos), int), [rho], box)
    assert phi == pytest.approx(math.pi / 6, rel=1e-9)
    assert m == pytest.approx(math.pi / 6 * rho * 5 * 5 * 4.5 * a**3, rel=1e-9)
    inside = np.all((pos >= np.array(box[::2])) & (pos < np.array(box[1::2])), axis=1)
    phi_centres = inside.sum() * 4 / 3 * math.pi * R**3 / (5 * 5 * 4.5 * a**3)
    assert abs(phi_centres - math.pi / 6) > 0.05
    # a strike-off h above a plane of centres cuts every sphere of it: the slice pi (r^2 h - h^3 / 3)
    h = 0.6 * R
    m, _ = measure_box(pos, np.full(len(pos), R), np.full(len(pos), rho), np.zeros(len(pos), int), [rho],
                       (lo, lo + 5 * a, lo, lo + 5 * a, z0, z0 + h))
    assert m == pytest.approx(25 * rho * math.pi * (R**2 * h - h**3 / 3), rel=1e-9)


def test_fcc_lattice_and_the_periodic_y_images():
    pos, a = fcc(6)
    n = len(pos)
    rho = np.full(n, 1780.0)
    # y periodic with period 6 a: a box across the whole period wraps the cut spheres round
    W = 6 * a
    box = (1.3 * a, 4.3 * a, 0.0, W, 1.7 * a, 4.7 * a)
    m, phi = measure_box(pos, np.full(n, R), rho, np.zeros(n, int), [1780.0], box, period_y_m=W)
    assert phi == pytest.approx(math.pi / (3 * math.sqrt(2)), rel=1e-9)
    # two species: the packing sums volumes, the mass sums each species' own density
    spec = (np.arange(n) % 2).astype(int)
    rho2 = np.where(spec == 0, 1300.0, 1780.0)
    m2, phi2 = measure_box(pos, np.full(n, R), rho2, spec, [1300.0, 1780.0], box, period_y_m=W)
    assert phi2 == pytest.approx(phi, rel=1e-9)
    assert m2 / (3 * a * W * 3 * a) == pytest.approx(phi * 0.5 * (1300 + 1780), rel=0.02)
    prof = packing_profile(pos, np.full(n, R), rho, np.zeros(n, int), [1780.0], (1.3 * a, 4.3 * a),
                           (0.0, W), np.array([1.0, 2.0, 3.0, 4.0]) * a, period_y_m=W)
    assert prof == pytest.approx([math.pi / (3 * math.sqrt(2))] * 3, rel=1e-9)
    with pytest.raises(InputError):
        measure_box(pos, np.full(n, R), rho, np.zeros(n, int), [1780.0], (1, 0, 0, 1, 0, 1))


def test_cup_wall_species_interacts_like_the_wall():
    par = pair_table(load_dem("peek-cf30"))
    S = par.shape[0] - 1
    out, k = _par_with_cup_wall(par)
    assert k == S and out.shape == (S + 2, S + 2, par.shape[2])
    assert np.array_equal(out[:S, :S], par[:S, :S])
    for s in range(S):
        assert np.array_equal(out[k, s], par[S, s]) and np.array_equal(out[s, k], par[s, S])
        assert np.array_equal(out[S + 1, s], par[S, s])      # the substrate is still the wall
    assert out[k, 0, DEFAULT_LAW.column("w")] == 0.0          # no adhesion on the cup wall


@pytest.mark.slow
def test_a_small_real_pour_packs_in_the_physical_range():
    """A cohesive PEEK pour (JKR, rolling friction) settles looser than random close packing
    (0.64) and denser than the loosest cohesive packings (~0.35 at this Bond number)."""
    # a small cup, a shorter rain, and G = 1e7 Pa (as the angle-of-repose test) for a ~3x
    # larger time step: minutes, not tens of minutes
    # issue 12's drag-free pour from 25 mm (the gentle air fill, slower to settle, is tap_density's test)
    st = BulkDensitySettings(**{**DRAG_FREE_POUR, "rain_solid_fraction": 0.2}, cup_length_d50=9.0, cup_width_d50=5.0,
                             fill_height_d50=10.0, shear_modulus_Pa=1e7, max_time_s=8e-3)
    r = simulated_bulk_density("peek", seed=1, settings=st)
    assert r.settled and r.particles_lost == 0
    assert 0.35 <= r.packing_fraction <= 0.64
    assert r.density_kg_m3 == pytest.approx(r.packing_fraction * 1300.0, rel=1e-9)
    assert r.box_m[5] > r.box_m[4] and r.box_m[4] > 0
    assert 300 <= r.spheres <= 2000
    # the box is bulk: the profile inside it is flat within the scatter of a small sample
    z = np.asarray(r.profile_z_m)
    inside = np.asarray(r.profile_packing)[(z > r.box_m[4]) & (z < r.box_m[5])]
    assert len(inside) >= 3 and inside.std() < 0.08


def test_the_rain_is_overlap_free_and_clear_of_the_walls():
    from pbfwindow.spreading.bulk_density import rain_positions
    from pbfwindow.spreading.dem.factory import fibre_chain
    rng = np.random.default_rng(0)
    r = rng.uniform(5e-6, 40e-6, 600)
    bodies = [(np.zeros((1, 3)), np.array([x])) for x in r]
    fib = fibre_chain(60e-6, 7e-6)
    bodies += [(fib, np.full(len(fib), 3.5e-6))] * 50
    L, W, H = 0.5e-3, 0.3e-3, 2e-3
    pos = rain_positions(bodies, L, W, H, rng)
    rad = np.concatenate([b[1] for b in bodies])
    owner = np.concatenate([np.full(len(b[1]), k) for k, b in enumerate(bodies)])
    assert np.all(pos[:, 0] - rad >= 0) and np.all(pos[:, 0] + rad <= L)
    assert np.all(pos[:, 2] - rad >= 0) and np.all(pos[:, 2] + rad <= H)
    assert np.all((pos[:, 1] >= 0) & (pos[:, 1] < W))
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 1] -= W * np.round(d[..., 1] / W)
    gap = np.linalg.norm(d, axis=2) - (rad[:, None] + rad[None, :])
    other = owner[:, None] != owner[None, :]
    assert gap[other].min() >= -1e-12
