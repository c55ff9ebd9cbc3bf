"""Angle of repose of a small PEEK heap, and a blend's heap with its fibre clumps."""

import numpy as np

from pbfwindow.spreading.dem.repose import angle_of_repose, surface_angle


def test_surface_angle_of_an_exact_triangle():
    x = np.linspace(-1e-3, 1e-3, 4001)
    z = 0.5e-3 - np.abs(x) * np.tan(np.radians(40.0))
    z = np.maximum(z, 0.0)
    ang, left, right, H, *_ = surface_angle(x, z, np.zeros_like(x), 20e-6)
    assert abs(ang - 40.0) < 0.5 and abs(left - 40.0) < 0.5 and abs(right - 40.0) < 0.5


def test_peek_heap_angle_physical_and_stable():
    """Cohesive PEEK stands at a steep angle (measured 36.4 deg at 3 ms for seed 0).
    The small heap still creeps slowly (about 2.5 deg per 0.5 ms at 3 ms, see docs)."""
    r = angle_of_repose("peek", particles=600, seed=0)
    assert 25.0 < r.angle_deg < 60.0, r.angle_deg
    assert abs(r.angle_later_deg - r.angle_deg) < 4.0
    assert r.height_m > 0.15e-3


def test_heap_is_reproducible_for_a_seed():
    a = angle_of_repose("peek", particles=100, seed=3, settle_time_s=0.3e-3, check_time_s=1e-5)
    b = angle_of_repose("peek", particles=100, seed=3, settle_time_s=0.3e-3, check_time_s=1e-5)
    assert a.angle_deg == b.angle_deg and np.array_equal(a.profile_z_m, b.profile_z_m)


def test_a_blend_heap_holds_its_fibre_clumps():
    """PEEK/CF_30wt%: the spheres counted, the fibres (coarse-grained 3x, as the study's) added by
    their mass fraction as clumps, with the calibrated law's sub-models."""
    from pbfwindow.spreading.dem.law import ContactLaw
    from pbfwindow.spreading.dem.params import PairScales
    r = angle_of_repose("peek-cf30", particles=60, seed=2, settle_time_s=0.05e-3, check_time_s=1e-5,
                        fibre_coarse_grain=3.0, contact=ContactLaw(cohesion="jkr_edem", rolling="edem"),
                        pair_scales=PairScales(surface_energy=2.0))
    assert r.clumps >= 3 and r.particles > 60 + 3 * r.clumps
    assert np.isfinite(r.angle_deg) and r.height_m > 0
