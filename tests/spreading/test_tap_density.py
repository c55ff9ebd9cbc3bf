"""The tapped-density test: the gentle fill's arrival speeds, the convergence rule, and a small
coarse cohesive cup tapped to its plateau."""

import math

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.spreading.bulk_density import stokes_fall, terminal_velocity
from pbfwindow.spreading.tap_density import TapSettings, converged, tapped_density

G = 9.81


def test_the_fall_from_the_funnel_through_air():
    """Drag-free: sqrt(2 g h).  With Stokes drag: the solution of v' = g (1 - v / v_t), checked
    by integrating it; a long fall ends at v_t; a D50 PEEK sphere from 25 mm arrives at 0.087 m/s."""
    t, v = stokes_fall(0.025, 0.0, math.inf)
    assert v == pytest.approx(math.sqrt(2 * G * 0.025), rel=1e-12) and t == pytest.approx(v / G, rel=1e-12)
    d, rho, mu = 47e-6, 1300.0, 1.8e-5
    vt = float(terminal_velocity(rho * math.pi / 6 * d**3, math.pi / 6 * d**3, mu))
    assert vt == pytest.approx(rho * d**2 * G / (18 * mu), rel=1e-12)
    assert stokes_fall(0.025, 0.0, vt)[1] == pytest.approx(vt, rel=1e-9)
    h, z, vv, dt = 1e-3, 0.0, 0.02, 1e-7         # starting at 0.02 m/s, 1 mm of fall, RK2
    steps = 0
    while z < h:
        a = G * (1 - vv / vt)
        vm = vv + 0.5 * dt * a
        z += dt * vm
        vv += dt * G * (1 - vm / vt)
        steps += 1
    t, v = stokes_fall(h, 0.02, vt)
    assert v == pytest.approx(vv, rel=1e-4) and t == pytest.approx(steps * dt, rel=1e-3)
    assert terminal_velocity(1.0, 1.0, 0.0) == math.inf


def test_convergence_compares_the_means_of_the_last_two_windows():
    rising = [600.0 * (1.1 - 0.1 * math.exp(-n / 3)) for n in range(1, 40)]
    n = next(k for k in range(1, 40) if converged(rising[:k], 5, 0.005))
    last, before = np.mean(rising[n - 5:n]), np.mean(rising[n - 10:n - 5])
    assert abs(last - before) < 0.005 * last
    assert abs(np.mean(rising[n - 6:n - 1]) - np.mean(rising[n - 11:n - 6])) >= 0.005 * np.mean(rising[n - 6:n - 1])
    assert not converged([600.0] * 9, 5, 0.005) and converged([600.0] * 10, 5, 0.005)
    assert TapSettings().tap_speed_m_s == pytest.approx(0.2426, abs=1e-4)       # sqrt(2 g 3 mm)
    with pytest.raises(InputError, match="tap max_taps"):
        TapSettings.build({"max_taps": 0})


@pytest.mark.slow
def test_taps_raise_a_cohesive_cup_to_a_plateau(coarse_material):
    """A small cup of the coarse powder with ten times the surface energy (its Bond number like
    a 45 um PEEK sphere's): poured at ~0.44 packing, the taps compact it by ~10 % (measured
    567.8 -> 626.9 kg/m3 in 9 taps), window by window, until the last three taps' mean is within
    1 % of the three before."""
    r = tapped_density(coarse_material, seed=0,
                       settings={"cup_length_d50": 6.0, "cup_width_d50": 4.0, "fill_height_d50": 6.0,
                                 "pair_scales": {"surface_energy": 10.0}},
                       taps={"max_taps": 15, "window_taps": 3, "tolerance": 0.01, "settle_min_s": 0.3e-3})
    assert r.poured.settled and r.particles_lost == 0
    assert r.converged and r.taps < 15
    assert r.hausner_ratio >= 1.04
    d = np.r_[r.poured_density_kg_m3, r.density_per_tap_kg_m3]
    windows = [d[k:k + 3].mean() for k in range(0, len(d) - 2, 3)]
    assert all(b >= a * (1 - 0.01) for a, b in zip(windows, windows[1:])), windows     # rising, within the tolerance
    assert windows[-1] > windows[0] * 1.04
    assert r.tapped_density_kg_m3 == pytest.approx(np.mean(r.density_per_tap_kg_m3[-3:]), rel=1e-12)
    assert r.tap_speed_m_s == pytest.approx(math.sqrt(2 * G * 3e-3), rel=1e-12)
    assert len(r.settle_time_per_tap_s) == r.taps and min(r.settle_time_per_tap_s) >= 0.3e-3 - 1e-9
