"""Whole-system checks: energy conservation, periodic boundary, guard, determinism."""

import numpy as np
import pytest

from pbfwindow.spreading.dem.engine import BlowUpError, Dem, Walls
from pbfwindow.spreading.dem.factory import deposit
from pbfwindow.spreading.dem.law import ACTIVE
from pbfwindow.spreading.dem.params import rayleigh_time_step
from pbfwindow.errors import InputError

W = 0.3e-3


def _packing(n=200, seed=3, rmin=15e-6, rmax=30e-6):
    rng = np.random.default_rng(seed)
    r = rng.uniform(rmin, rmax, n)
    pos = deposit([(np.zeros((1, 3)), np.array([x])) for x in r], (0.0, 0.4e-3), W, rng)
    return pos, r


def test_energy_conserved_undamped_frictionless(make_table, peek_table):
    """e = 1, mu = 0, no adhesion, no rolling friction: KE + PE constant within 0.5 %."""
    par = make_table(peek_table, e=1.0, mu=0.0, mur=0.0, w=0.0)
    pos, r = _packing()
    pos[:, 2] += 20e-6                                  # drop from a little height
    dt = 0.1 * rayleigh_time_step(r.min(), 1300, 1e8, 0.38)
    d = Dem(pos, r, 1300, np.zeros(len(r), int), par, width_m=W, time_step_s=dt)
    rng = np.random.default_rng(0)
    d.set_body_velocity(v=rng.normal(0, 0.02, (len(r), 3)))
    m = d.bm

    def energy():
        return d.kinetic_energy() + float(np.sum(m * 9.81 * d.bx[:, 2]))

    e0 = energy()
    ke0 = d.kinetic_energy()
    d.run(20000)
    assert d.kinetic_energy() > 0.1 * ke0               # still bouncing: nothing dissipated it
    assert abs(energy() - e0) < 5e-3 * ke0 + 1e-3 * abs(e0 - float(np.sum(m * 9.81 * r)))


def test_periodic_cluster_keeps_contacts_and_forces(peek_table):
    """A cohesive cluster straddling y = 0 evolves exactly like the same cluster in the middle."""
    pos, r = _packing(60, seed=5)
    o = np.argsort(pos[:, 1])
    pos, r = pos[o], r[o]
    res = []
    for shift in (0.0, 0.5 * W):
        p = pos.copy()
        p[:, 1] = (p[:, 1] + shift) % W
        d = Dem(p, r, 1300, np.zeros(len(r), int), peek_table, width_m=W, time_step_s=2e-8)
        rng = np.random.default_rng(2)
        d.set_body_velocity(v=rng.normal(0, 0.05, (len(r), 3)))
        d.run(5000)
        x = d.bx.copy()
        x[:, 1] = (x[:, 1] - shift) % W
        res.append((x, d.bv.copy(), int(np.count_nonzero(d.hist[:, ACTIVE]))))
    assert res[0][2] == res[1][2] and res[0][2] > 20
    dy = res[0][0] - res[1][0]
    dy[:, 1] -= W * np.round(dy[:, 1] / W)
    assert np.abs(dy).max() < 1e-12
    assert np.allclose(res[0][1], res[1][1], rtol=1e-7, atol=1e-10)


def test_results_do_not_depend_on_thread_count(peek_table):
    """The same packing on 1 and on 2 threads ends bit-identical (race-free kernels)."""
    import numba
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip(f"numba has {numba.config.NUMBA_NUM_THREADS} thread(s) here: nothing to compare")
    pos, r = _packing(120, seed=8)
    out, seen = [], {}
    try:
        for th in (1, 2):
            numba.set_num_threads(th)
            d = Dem(pos, r, 1300, np.zeros(len(r), int), peek_table, width_m=W, time_step_s=2e-8)
            d.parallel_min_spheres = 0        # else run() drops to 1 thread below 1500 moving spheres
            d.run(3000, callback=lambda eng, th=th: seen.setdefault(th, set()).add(numba.get_num_threads()))
            out.append(d.bx.copy())
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert seen == {1: {1}, 2: {2}}           # the runs really used 1 and 2 threads
    assert np.array_equal(out[0], out[1])


def test_blow_up_guard_names_time_step(peek_table):
    pos, r = _packing(50, seed=1)
    dt_r = rayleigh_time_step(r.min(), 1300, 1e8, 0.38)
    d = Dem(pos, r, 1300, np.zeros(len(r), int), peek_table, width_m=W, time_step_s=30 * dt_r)
    d.set_body_velocity(v=np.tile([0.0, 0.0, -1.0], (len(r), 1)))
    with pytest.raises(BlowUpError) as ei:
        d.run(5000)
    assert "time_step_s" in str(ei.value) and "try time_step_s <=" in str(ei.value)
    assert ei.value.roller_x_m is None and ei.value.time_s == pytest.approx(d.time_s)     # no roller: where in time
    assert ei.value.diameter_m == 2 * r.max()


def test_initial_overlap_is_refused(peek_table):
    with pytest.raises(InputError, match="initial overlap"):
        Dem([[0, 0, 1e-3], [30e-6, 0, 1e-3]], [20e-6, 20e-6], 1300, [0, 0], peek_table,
            width_m=W, time_step_s=1e-8)


def test_particles_leaving_the_domain_are_counted(peek_table):
    d = Dem([[0, 0.1e-3, 1e-3]], [20e-6], 1300, [0], peek_table, width_m=W, time_step_s=1e-7,
            domain=(-1e-3, 1e-3, -1e-3, 1e-2))
    d.set_body_velocity(v=np.array([[50.0, 0, 0]]))
    d.max_speed = 100.0
    d.run(400)
    assert d.lost == 1 and d.bactive[0] == 0


def test_one_step_chunks_rebuild_the_list(peek_table):
    """run(1) repeated equals one run(n): the displacement trigger rebuilds the list
    whatever the chunk, so fast spheres never pass through each other."""
    def pair():
        pos = [[0.0, 0.25e-3, 1e-3], [4 * 25e-6, 0.25e-3, 1e-3]]
        d = Dem(pos, [25e-6, 25e-6], 1300.0, [0, 0], peek_table, width_m=0.5e-3,
                time_step_s=2e-9, gravity=[0, 0, 0], walls=Walls(substrate=False))
        d.set_body_velocity(v=np.array([[0.5, 0, 0], [-0.5, 0, 0]]))
        return d
    a, b = pair(), pair()
    n = 120_000
    a.run(n)
    for _ in range(n // 1000):
        for _ in range(1000):
            b.run(1)
    assert a.bv[0, 0] < 0 < a.bv[1, 0]            # they bounced
    np.testing.assert_allclose(b.bx, a.bx, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(b.bv, a.bv, rtol=1e-9, atol=1e-15)
    assert b.rebuilds > 3


def test_stocked_body_is_out_of_the_run_until_fed(peek_table):
    """A body in stock neither moves nor touches anything, even parked inside another sphere;
    fed, it falls under gravity from where it was put, and a checkpoint keeps the stock."""
    r = 25e-6
    pos = [[0.1e-3, 0.15e-3, r], [0.1e-3, 0.15e-3, r]]          # the stock overlaps sphere 0
    d = Dem(pos, [r, r], 1300.0, [0, 0], peek_table, width_m=W, time_step_s=2e-8,
            stock_key=[np.inf, 0.5])
    assert d.bactive.tolist() == [1, 0] and len(d.nj) == 0      # no pair with the stock
    d.run(2000)
    assert np.array_equal(d.bx[1], [0.1e-3, 0.15e-3, r])       # held where it was parked
    assert d.kinetic_energy() < 1e-20                           # nothing pushed sphere 0
    with pytest.raises(ValueError):
        d.feed(np.array([0]), np.zeros((1, 3)), np.zeros(3))   # only stock can be fed
    e = Dem.from_arrays({k: np.copy(v) for k, v in d.state_arrays().items()})
    assert np.array_equal(e.bstock, d.bstock) and e.stocked(1.0).tolist() == [1]
    assert d.stocked(0.4).tolist() == []
    z0 = 1e-3
    assert d.feed(d.stocked(1.0), np.array([[0.3e-3, 0.15e-3, z0]]), np.zeros(3)) == 1
    assert d.bactive[1] == 1 and np.isinf(d.bstock[1]) and np.array_equal(d.sx[1], d.bx[1])
    n = 1000
    d.run(n)              # free fall z0 - g t^2 / 2 (the first half-kick has no force yet)
    t = n * d.dt
    assert d.bx[1, 2] == pytest.approx(z0 - 0.5 * 9.81 * t * t, abs=9.81 * t * d.dt)
    assert d.bx[1, 2] < z0 - 0.5 * 9.81 * t * (t - 2 * d.dt)


def test_frozen_body_is_held_until_a_fast_neighbour_can_reach_it(peek_table):
    """Frozen: no integration, even under gravity; a free body faster than the wake speed
    within list range releases it, a slow one does not."""
    r = 25e-6
    pos = [[0.1e-3, 0.15e-3, 0.5e-3], [0.1e-3 + 2 * r + 1e-7, 0.15e-3, 0.5e-3]]
    d = Dem(pos, [r, r], 1300.0, [0, 0], peek_table, width_m=W, time_step_s=2e-8,
            walls=Walls(substrate=False))
    assert d.freeze(np.array([True, False])) == 1
    d.run(500)
    assert np.array_equal(d.bx[0], pos[0])                      # held against gravity
    assert d.wake(1e-2) == 0                                    # its neighbour falls slowly
    d.set_body_velocity(v=np.array([[0.0, 0, 0], [-0.1, 0, 0]]))
    assert d.wake(1e-2) == 1 and d.bfixed[0] == 0
    d.run(2000)
    assert d.bx[0, 2] < pos[0][2] and d.bv[0, 0] < 0            # released: falls and is pushed


@pytest.mark.parametrize("width", [0.12e-3, 0.6e-3])       # a reach that wraps the width, and one that does not
def test_neighbour_list_is_every_pair_in_reach_once(width):
    """The cell search (each pair found by its larger sphere, cells sized by cost) gives exactly
    the brute-force list: every pair within r_i + r_j + extra once, as (i, j > i) with sorted rows,
    no pair of two held spheres, none inside one body, none with an inactive sphere."""
    from pbfwindow.periodic import minimum_image
    from pbfwindow.spreading.dem.neighbours import ListSpheres, neighbour_list

    rng = np.random.default_rng(11)
    n = 1500
    r = np.exp(rng.normal(np.log(12e-6), 0.6, n)).clip(4e-6, 70e-6)    # a broad PSD, as PEEK's
    r[:5] = r[5]                                                          # equal radii tie
    x = np.c_[rng.uniform(0, 1.5e-3, n), rng.uniform(0, width, n), rng.uniform(0, 0.3e-3, n)]
    x[-1] = [40e-3, 0.0, 30e-3]                                           # a stray far out
    body = np.arange(n)
    body[10:13] = 10                                                      # a clump
    nb = n
    fixed = (rng.random(nb) < 0.3).astype(np.int8)
    active = (rng.random(nb) > 0.05).astype(np.int8)
    x[1] = x[0] + [2 * r[0] + 1e-6, 0.0, 0.0]                            # a tie in reach
    fixed[:2], active[:2] = 0, 1
    extra = 3e-6
    e = np.zeros(0, np.int64)
    start, nj, hist, tstart, tslot = neighbour_list(ListSpheres(x, r, body, fixed, active), width, extra,
                                                    (np.zeros(n + 1, np.int64), e, np.zeros((0, 7))))
    got = {(i, int(j)) for i in range(n) for j in nj[start[i]:start[i + 1]]}
    assert len(got) == len(nj) and all(np.all(np.diff(nj[start[i]:start[i + 1]]) > 0) for i in range(n))
    d = x[:, None, :] - x[None, :, :]
    d[..., 1] = minimum_image(d[..., 1], width)
    near = np.sqrt((d**2).sum(-1)) < r[:, None] + r[None, :] + extra
    ok = (active[body][:, None] != 0) & (active[body][None, :] != 0) & (body[:, None] != body[None, :]) \
        & ~((fixed[body][:, None] != 0) & (fixed[body][None, :] != 0))
    i, j = np.nonzero(np.triu(near & ok, 1))
    want = set(zip(i.tolist(), j.tolist()))
    assert got == want and len(want) > 500
    # the transposed index lists every slot of j once
    assert sorted(tslot.tolist()) == list(range(len(nj)))
    assert all(np.all(nj[tslot[tstart[k]:tstart[k + 1]]] == k) for k in range(n))


def _roller_behind(sphere_x, sphere_z, r, R, bottom, u, lead=5e-6):
    """A roller (axis along y) whose lowest point is at `bottom`, its surface `lead` behind a
    sphere (radius r at x, z), advancing on it at u."""
    ez = sphere_z - (R + bottom)
    x0 = sphere_x - np.sqrt((R + r) ** 2 - ez ** 2) - lead
    return Walls(roller=True, roller_x0_m=x0, roller_z_m=R + bottom, roller_radius_m=R, speed_m_s=u,
                 omega_rad_s=5.0)


def test_roller_wakes_and_pushes_a_frozen_sphere_it_touches(peek_table):
    """A frozen sphere standing above the roller's lowest point is woken at the step the roller
    first touches it (overlap below one step of roller travel) and pushed ahead; before, the
    roller passed through it."""
    r, R, u, dt = 25e-6, 0.5e-3, 0.5, 2e-8
    walls = _roller_behind(0.0, r, r, R, 10e-6, u)
    d = Dem([[0.0, 0.1e-3, r]], [r], 1300.0, [0], peek_table, width_m=W, time_step_s=dt, walls=walls)
    assert d.freeze(np.array([True])) == 1
    woke = []

    def watch(e):
        if e.bfixed[0] == 0 and not woke:
            xr = walls.roller_x0_m + u * e.time_s
            woke.append(R + r - np.hypot(e.sx[0, 0] - xr, e.sx[0, 2] - walls.roller_z_m))

    d.run(8000, callback=watch)
    assert len(woke) == 1 and 0.0 < woke[0] <= u * dt
    assert d.bfixed[0] == 0 and d.bx[0, 0] > 50e-6 and d.bv[0, 0] > 0.5 * u     # pushed ahead


def test_roller_sweeps_a_base_sphere_it_touches(peek_table):
    """The roller never meets the base in the spreading scenario (the base lies below base_top,
    the roller's lowest point a layer above), but the engine does not let it pass through one
    that stands in its way: the base sphere is released as powder and pushed ahead."""
    r, R, u = 25e-6, 0.5e-3, 0.2
    d = Dem([[0.0, 0.1e-3, r]], [r], 1300.0, [0], peek_table, width_m=W, time_step_s=2e-8,
            fixed=[True], walls=_roller_behind(0.0, r, r, R, 30e-6, u))
    d.run(10000)                                                # 40 um of roller travel
    assert d.bfixed[0] == 0 and d.stk[0] == 0 and not d.base_bodies()[0]
    assert d.bx[0, 0] > 20e-6 and d.bv[0, 0] > 0.5 * u


def test_sphere_wedged_between_roller_and_base_squeezes_through(peek_table):
    """A jam: a free sphere in a pocket of two base spheres, its top 26 um above the roller's
    lowest point.  Held rigid, the base left it no way out and the roller's travel (not the time
    step) crushed it past the guard; now the overloaded base spheres give way on their tethers,
    the sphere sinks into the pocket, passes under the roller, and the base springs back."""
    rb, rf, L, R, bottom, u = 15e-6, 25e-6, 30e-6, 0.5e-3, 40e-6, 0.2
    h = rb + np.sqrt((rb + rf) ** 2 - L * L) + 0.1e-6
    walls = _roller_behind(0.0, h, rf, R, bottom, u)
    pos = [[-L, 0.1e-3, rb], [L, 0.1e-3, rb], [0.0, 0.1e-3, h]]
    d = Dem(pos, [rb, rb, rf], 1300.0, [0, 0, 0], peek_table, width_m=W, time_step_s=2e-8,
            fixed=[True, True, False], walls=walls)
    worst = []
    d.run(int((walls.roller_radius_m * 0.2 - walls.roller_x0_m) / u / d.dt),
          callback=lambda e: worst.append(e._overlaps().max()))
    x = d.sphere_positions()
    assert x[2, 0] < walls.roller_x0_m + u * d.time_s - 0.1 * R           # passed under: behind the axis
    tethered = d.stk[np.argsort(d.order)] > 0
    assert tethered.tolist() == [True, True, False] and d.base_bodies().sum() == 2
    assert max(worst) < 0.35                                              # far from the guard's 0.5
    assert np.linalg.norm(x[:2] - np.array(pos[:2]), axis=1).max() < 0.5 * rb    # held near their anchors
