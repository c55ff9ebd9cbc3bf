"""Stokes air drag in the engine: a falling sphere and a falling clump reach their analytic
terminal velocities along the analytic transient; off, the free fall is untouched."""

import math

import numpy as np
import pytest

from pbfwindow.errors import InputError
from pbfwindow.spreading.dem.engine import Dem, Walls, _chain_properties
from pbfwindow.spreading.dem.params import load_dem, pair_table

MU = 1.8e-5          # air, Pa s
G = 9.81
RHO = 1300.0


@pytest.fixture(scope="module")
def par():
    return pair_table(load_dem("peek", 1e7))


def falling(par, pos, rad, clump_id=None, mu=MU, dt=2e-6):
    return Dem(pos, rad, RHO, np.zeros(len(rad), np.int64), par, width_m=1.0, time_step_s=dt, clump_id=clump_id,
               walls=Walls(substrate=False), air_viscosity_Pa_s=mu, max_speed_m_s=10.0)


def test_a_sphere_falls_along_the_stokes_solution_to_its_terminal_velocity(par):
    """From the state after the first step (the engine starts with no force on the body, so the
    first half-kick lags by half a step), v(t) = v_t + (v1 - v_t) e^(-t/tau) and its integral
    z(t), to second order in dt / tau (measured: 1e-8 at dt = tau / 3200)."""
    r = 20e-6
    d = falling(par, [[0.0, 0.5, 0.0]], [r])
    vt = RHO * (2 * r) ** 2 * G / (18 * MU)          # 0.0629 m/s
    tau = vt / G                                      # 6.4 ms
    d.run(1)
    v1, z1 = d.bv[0, 2], d.bx[0, 2]
    steps = int(round(tau / d.dt))
    for k in range(1, 5):
        d.run(steps)
        t = k * steps * d.dt
        assert d.bv[0, 2] == pytest.approx(-vt + (v1 + vt) * math.exp(-t / tau), rel=1e-6), k
        assert d.bx[0, 2] == pytest.approx(z1 - vt * t + (v1 + vt) * tau * -math.expm1(-t / tau), rel=1e-6), k
    d.run(30 * steps)                                 # 34 tau: at rest in the air's frame
    assert d.bv[0, 2] == pytest.approx(-vt, rel=1e-9)
    assert d.bv[0, 0] == 0.0 and d.bv[0, 1] == 0.0


def test_a_clump_falls_at_the_terminal_velocity_of_its_volume_equivalent_sphere(par):
    r = 10e-6
    chain = np.array([[0.0, 0.5, 0.0], [1.5 * r, 0.5, 0.0], [3.0 * r, 0.5, 0.0]])
    d = falling(par, chain, np.full(3, r), clump_id=np.zeros(3, np.int64))
    _, _, _, vol = _chain_properties(chain, np.full(3, r), 1.0)
    assert d.bvol[0] == pytest.approx(vol, rel=1e-12) and vol < 3 * 4 / 3 * math.pi * r**3
    deff = (6 * vol / math.pi) ** (1 / 3)
    vt = d.bm[0] * G / (3 * math.pi * MU * deff)
    d.run(int(round(40 * vt / G / d.dt)))
    assert d.bv[0, 2] == pytest.approx(-vt, rel=1e-9)


def test_without_air_the_fall_is_drag_free_and_a_restart_keeps_the_drag(par):
    d = falling(par, [[0.0, 0.5, 0.0]], [20e-6], mu=0.0, dt=1e-5)
    assert d.drag.size == 0
    d.run(1)
    v1 = d.bv[0, 2]
    d.run(1000)
    assert d.bv[0, 2] == pytest.approx(v1 - G * 1000 * 1e-5, rel=1e-12)
    # with drag: a copy made from the saved state runs on exactly as the original
    a = falling(par, [[0.0, 0.5, 0.0], [1e-3, 0.5, 0.0]], [20e-6, 30e-6])
    a.run(500)
    b = Dem.from_arrays({k: np.copy(v) for k, v in a.state_arrays().items()})
    a.run(500)
    b.run(500)
    assert np.array_equal(a.bv, b.bv) and b.air_viscosity == MU
    with pytest.raises(InputError, match="air_viscosity_Pa_s"):
        a.set_air_viscosity(-1.0)
