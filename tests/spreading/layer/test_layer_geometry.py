"""Sphere-box volumes and height maps against exact values and brute force."""

import math

import numpy as np
import pytest

from pbfwindow.spreading.layer.geometry import (GL_JAC, GL_MAP, disc_rectangle_area, height_map,
                                      region_masses, sphere_box_volume)

R = 1.0
V = 4.0 / 3.0 * math.pi
BIG = 10.0


def vol(*box, r=R):
    return sphere_box_volume(r, *box, GL_MAP, GL_JAC)


def cap(h, r=R):
    """Volume of the sphere above the plane at distance h from its centre."""
    return math.pi * (r - h) ** 2 * (2 * r + h) / 3.0


def test_inside_and_outside():
    assert vol(-BIG, BIG, -BIG, BIG, -BIG, BIG) == pytest.approx(V, rel=1e-14)
    assert vol(1.0, BIG, -BIG, BIG, -BIG, BIG) == 0.0
    assert vol(-BIG, BIG, -BIG, -1.0, -BIG, BIG) == 0.0


@pytest.mark.parametrize("h", [-0.97, -0.6, -0.3, 0.0, 0.25, 0.5, 0.77, 0.999])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_single_plane_is_the_spherical_cap(h, axis):
    box = [-BIG, BIG] * 3
    box[2 * axis] = h
    assert vol(*box) == pytest.approx(cap(h), rel=1e-8, abs=1e-14)


def test_symmetric_pieces_are_exact():
    assert vol(0, BIG, 0, BIG, 0, BIG) == pytest.approx(V / 8, rel=1e-10)      # octant
    assert vol(0, BIG, -BIG, 0, -BIG, BIG) == pytest.approx(V / 4, rel=1e-10)  # quarter
    assert vol(-BIG, 0, -BIG, BIG, -BIG, BIG) == pytest.approx(V / 2, rel=1e-10)


def test_slab_between_two_planes():
    # slab |z| < 0.4 of a sphere: V - 2 caps
    assert vol(-BIG, BIG, -BIG, BIG, -0.4, 0.4) == pytest.approx(V - 2 * cap(0.4), rel=1e-10)
    # x-slab cut again by y: by symmetry a quarter of (V - 2 cap) for x in (0, .4), y > 0
    assert vol(0, 0.4, 0, BIG, -BIG, BIG) == pytest.approx((V - 2 * cap(0.4)) / 4, rel=1e-9)


def test_random_partitions_sum_to_the_sphere():
    rng = np.random.default_rng(1)
    for _ in range(6):
        edges = [np.sort(np.concatenate(([-2.0], rng.uniform(-1, 1, 3), [2.0]))) for _ in range(3)]
        ex, ey, ez = edges
        total = sum(vol(ex[i], ex[i + 1], ey[j], ey[j + 1], ez[k], ez[k + 1])
                    for i in range(4) for j in range(4) for k in range(4))
        assert total == pytest.approx(V, rel=1e-9)


def test_generic_box_against_brute_force_quadrature():
    # independent check: exact chord length in z, midpoint rule in x and y
    b = (-0.3, 0.8, -0.95, 0.2, -0.5, 0.6)
    n = 600
    g = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(b[0] + (b[1] - b[0]) * g, b[2] + (b[3] - b[2]) * g, indexing="ij")
    zt = np.sqrt(np.clip(1 - X ** 2 - Y ** 2, 0, None))
    chord = np.clip(np.minimum(zt, b[5]) - np.maximum(-zt, b[4]), 0, None)
    brute = chord.sum() * (b[1] - b[0]) * (b[3] - b[2]) / n ** 2
    assert vol(*b) == pytest.approx(brute, rel=2e-5)


def test_disc_rectangle_area():
    rho = 0.7
    assert disc_rectangle_area(rho, -1, 1, -1, 1) == pytest.approx(math.pi * rho ** 2, rel=1e-14)
    assert disc_rectangle_area(rho, 0, 1, 0, 1) == pytest.approx(math.pi * rho ** 2 / 4, rel=1e-12)
    # segment beyond x = 0.3: rho^2 acos(d/rho) - d sqrt(rho^2 - d^2)
    seg = rho ** 2 * math.acos(0.3 / rho) - 0.3 * math.sqrt(rho ** 2 - 0.09)
    assert disc_rectangle_area(rho, 0.3, 5, -5, 5) == pytest.approx(seg, rel=1e-12)
    assert disc_rectangle_area(rho, 0.8, 5, -5, 5) == 0.0


def test_region_masses_splits_a_sphere_across_the_periodic_boundary():
    r, P, rho = 1e-5, 1e-4, 1300.0
    pos = np.array([[5e-5, P - 0.5 * r, 5e-5]])          # pokes r/2 through y = P
    xe, ye = np.array([0.0, 1e-4]), np.array([0.0, 0.5 * P, P])
    m = region_masses(pos, [r], [rho], [0], [True], xe, ye, 0.0, 1e-4, period_y_m=P)
    full = 4 / 3 * math.pi * r ** 3 * rho
    capm = math.pi * (0.5 * r) ** 2 * (2 * r + 0.5 * r) / 3 * rho  # cap of height r/2
    assert m[0, 0, 0] == pytest.approx(capm, rel=1e-9)          # the part seen at y0
    assert m.sum() == pytest.approx(full, rel=1e-12)
    m_np = region_masses(pos, [r], [rho], [0], [True], xe, ye, 0.0, 1e-4, period_y_m=0.0)
    assert m_np[0, 0, 0] == 0.0 and m_np.sum() == pytest.approx(full - capm, rel=1e-9)


def test_region_masses_conserve_mass_of_many_spheres():
    rng = np.random.default_rng(4)
    n = 400
    pos = rng.uniform([0, 0, 0], [1e-3, 3e-4, 2e-4], (n, 3))
    rad = rng.uniform(5e-6, 3e-5, n)
    rho = rng.uniform(1000, 2000, n)
    sp = rng.integers(0, 2, n)
    use = rng.random(n) > 0.2
    xe = np.linspace(-1e-4, 1.1e-3, 4)
    ye = np.linspace(0, 3e-4, 4)
    m = region_masses(pos, rad, rho, sp, use, xe, ye, -1e-4, 4e-4, period_y_m=3e-4)
    mass = 4 / 3 * math.pi * rad ** 3 * rho
    for s in (0, 1):
        assert m[:, :, s].sum() == pytest.approx(mass[use & (sp == s)].sum(), rel=1e-10)


def brute_height_map(pos, rad, xc, yc, floor, period):
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    h = np.full(X.shape, floor)
    for shift in ((-period, 0.0, period) if period else (0.0,)):
        for p, r in zip(pos, rad):
            d2 = (X - p[0]) ** 2 + (Y - p[1] - shift) ** 2
            inside = d2 <= r * r
            h = np.where(inside, np.maximum(h, p[2] + np.sqrt(np.maximum(r * r - d2, 0))), h)
    return h


def test_height_map_against_brute_force_with_periodic_images():
    rng = np.random.default_rng(7)
    n = 120
    P = 2e-4
    pos = rng.uniform([-5e-5, 0, 0], [6e-4, P, 1e-4], (n, 3))
    rad = rng.uniform(5e-6, 4e-5, n)
    xc, yc, h = height_map(pos, rad, (0.0, 5e-4), (0.0, P), 3e-6, -1.0, period_y_m=P)
    ref = brute_height_map(pos, rad, xc, yc, -1.0, P)
    assert h.shape == (len(xc), len(yc))
    np.testing.assert_allclose(h, ref, rtol=0, atol=1e-15)
    # a single sphere: the apex is its top
    xc, yc, h1 = height_map(np.array([[1e-4, 1e-4, 2e-5]]), [3e-5], (0, 2e-4), (0, 2e-4), 2e-6, 0.0)
    assert h1.max() == pytest.approx(5e-5, abs=1e-8)
