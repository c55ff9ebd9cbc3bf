"""Runs against real LAMMPS (skipped without it): binary collisions, pull-off, roller, spreading."""

from __future__ import annotations

import math

import numpy as np
import pytest
from lammps_cases import fibre, fibre_across_y, material_with, two_spheres

from pbfwindow.errors import InputError
from pbfwindow.spreading.lammps import (
    LammpsRunError,
    headon_restitution,
    lammps_coeffs,
    pair_law,
    read_dump,
    run_lammps,
    run_spreading,
    simple_bed,
    write_deck,
)
from pbfwindow.spreading.lammps.contact import jkr_pulloff_force
from pbfwindow.spreading.lammps.detect import run_env
from pbfwindow.materials import load_material

pytestmark = pytest.mark.lammps

R0 = 23.35e-6          # D50 / 2


def _collide(lmp, tmp_path, mat, v, dt):
    st = two_spheres(radius=R0, v=v)
    steps = int(4e-6 / dt)
    write_deck(st, mat, tmp_path, layer_thickness_m=1e-4, speed_m_s=0.0, omega_rad_s=0.0,
               roller_diameter_m=1e-3, roller_x0_m=-5e-3, time_step_s=dt, steps=steps, dump_every=steps,
               lammps=lmp, gravity_m_s2=0.0, v_ref_m_s=v)
    run_lammps(tmp_path, executable=lmp, timeout_s=120)
    f = read_dump(tmp_path / "final.dump", st)
    assert f.complete
    return (f.velocity_m_s[1, 0] - f.velocity_m_s[0, 0]) / v


def _pair(mat):
    law = pair_law(mat, "peek", "peek")
    m = 4 / 3 * math.pi * R0**3 * 1300.0
    return law, 0.5 * R0, 0.5 * m


@pytest.mark.parametrize("e", [0.2746, 0.0841])
def test_headon_restitution_without_adhesion(lmp, tmp_path, e):
    """Non-adhesive head-on collision: LAMMPS reproduces the built-in restitution (EDEM law)."""
    mat = material_with(peek_peek={"surface_energy_J_m2": 0.0, "restitution": e})
    law, R, m = _pair(mat)
    e_ref = headon_restitution(R=R, m=m, E=law.E_eff, v=0.2, damping="edem", coeff=e)
    e_lmp = _collide(lmp, tmp_path, mat, 0.2, 2e-9)
    assert abs(e_lmp - e_ref) / e_ref < 0.01, (e_lmp, e_ref)
    assert abs(e_ref - e) / e < 0.002           # the EDEM formula is exact for Hertz here


def test_headon_jkr_collision(lmp, tmp_path):
    """PEEK-PEEK JKR collision at 0.2 m/s: within 2 % of the built-in law's restitution.

    dt = 2e-9 s so that the time-step error (about -1.5 % at 1.8e-8 s) stays out of it."""
    mat = load_material("peek")
    law, R, m = _pair(mat)
    e_ref = headon_restitution(R=R, m=m, E=law.E_eff, v=0.2, damping="edem", coeff=law.restitution,
                               w=law.work_of_adhesion)
    e_lmp = _collide(lmp, tmp_path, mat, 0.2, 2e-9)
    assert 0.15 < e_ref < 0.25
    assert abs(e_lmp - e_ref) / e_ref < 0.02, (e_lmp, e_ref)


def test_jkr_pulloff_force(lmp, tmp_path):
    """Slowly separated JKR pair: the largest tensile force is 1.5 pi w R* (within 2 %)."""
    mat = load_material("peek")
    law, R, m = _pair(mat)
    c = lammps_coeffs(law, lmp.rules, R_i=R0, R_j=R0, m_i=2 * m, m_j=2 * m, v_ref=0.2)
    x2 = 1e-3 + 2 * R0 - 5e-9                      # 5 nm overlap, then pull at 2e-5 m/s
    (tmp_path / "data.two").write_text(
        "two spheres\n\n2 atoms\n1 atom types\n\n0 3e-3 xlo xhi\n0 5e-4 ylo yhi\n0 2e-3 zlo zhi\n\n"
        f"Atoms # sphere\n\n1 1 {2 * R0:.12g} 1300 1e-3 2e-4 1e-3\n2 1 {2 * R0:.12g} 1300 {x2:.15g} 2e-4 1e-3\n")
    (tmp_path / "in.pull").write_text("\n".join([
        "units si", "atom_style sphere", "atom_modify map array", "boundary f f f", "newton off", "comm_modify vel yes",
        "read_data data.two", "neighbor 2e-6 bin", "pair_style granular",
        f"pair_coeff 1 1 {c.keywords()}", "timestep 5e-9", "group mover id 2",
        "fix pull mover move linear 2e-5 0 0",
        "variable f1 equal fx[1]", "fix out all print 20 \"${f1}\" file force.txt screen no",
        "run 140000", ""]))
    import subprocess
    subprocess.run([lmp.path, "-in", "in.pull", "-log", "none", "-nocite"], cwd=tmp_path, check=True,
                   capture_output=True, env=run_env(), timeout=300)
    f = np.loadtxt(tmp_path / "force.txt", comments="#")
    # force on sphere 1 points to +x (towards sphere 2) in tension
    tension = f.max()
    expected = jkr_pulloff_force(R, law.work_of_adhesion)
    assert abs(tension - expected) / expected < 0.02, (tension, expected)
    assert f[-1] == 0.0                           # contact broken at the end


def test_roller_pushes_and_lifts(lmp, tmp_path):
    """A sphere at the roller's front face is pushed along +x at u and dragged up by the
    counter-rotating surface (angular velocity (0, -omega, 0)); with omega reversed it is dragged down."""
    D, u, t = 5e-3, 0.2, 1.3e-4
    res = {}
    for omega in (50.0, -50.0):
        z_axis = t + D / 2
        st = two_spheres(radius=R0, v=0.0, z=z_axis)
        # one sphere, 1 um in front of the roller at axis height; the other far away
        st.position_m[0] = [1e-3, 2e-4, z_axis]
        st.position_m[1] = [2.5e-3, 2e-4, 2 * R0]
        d = tmp_path / f"w{omega:+.0f}"
        write_deck(st, load_material("peek"), d, layer_thickness_m=t, speed_m_s=u, omega_rad_s=omega,
                   roller_diameter_m=D, roller_x0_m=1e-3 - R0 - D / 2 - 1e-6, time_step_s=1.8e-8,
                   steps=4000, dump_every=4000, lammps=lmp, gravity_m_s2=0.0)
        run_lammps(d, executable=lmp, timeout_s=120)
        f = read_dump(d / "final.dump", st)
        res[omega] = f.velocity_m_s[0]
    assert 0.9 * u < res[50.0][0] < 1.3 * u
    assert res[50.0][2] > 1e-3 and res[-50.0][2] < -1e-3, res


def test_tiny_spreading_run_read_back(lmp, tmp_path):
    """A few hundred spheres on a fixed base, pushed by the roller: finite, complete, base untouched."""
    st, rx = simple_bed(n_pile=250, bed_length_m=2e-3, bed_width_m=0.3e-3, seed=3)
    res = run_spreading(st, load_material("peek"), layer_thickness_m=1.3e-4, speed_m_s=0.2, omega_rad_s=5.0,
                        roller_diameter_m=5e-3, roller_x0_m=rx - 0.0, time_step_s=3e-8, steps=6000, ranks=1,
                        out_dir=tmp_path, dump_every=2000)
    f = res.final_state
    assert f.complete and res.particles_lost == 0 and f.n == st.n
    assert np.all(np.isfinite(f.position_m))
    assert np.allclose(f.position_m[st.fixed], st.position_m[st.fixed], atol=1e-12)
    mob = ~st.fixed
    # gravity acted and nothing flew off: mobile spheres fell, none far above the pile
    assert np.mean(f.position_m[mob, 2]) < np.mean(st.position_m[mob, 2])
    assert f.position_m[mob, 2].max() < st.position_m[mob, 2].max() + 1e-5
    # the roller moved 36 um: the spheres within that reach of its surface were pushed forward
    z_axis = st.base_top_m + 1.3e-4 + 2.5e-3
    dist = np.hypot(st.position_m[:, 0] - rx, st.position_m[:, 2] - z_axis) - 2.5e-3 - st.radius_m
    near = mob & (dist < 25e-6)
    assert near.sum() >= 2
    assert np.mean(f.velocity_m_s[near, 0]) > 0.05
    assert np.mean(f.velocity_m_s[mob & (dist > 200e-6), 0]) < 0.01
    assert res.sphere_steps_per_s > 1e4 and res.steps == 6000
    # an intermediate dump is not a finished layer
    mid = read_dump(tmp_path / "dump" / "traj.2000.dump", st, deck_dir=tmp_path)
    assert not mid.complete


def test_failed_and_killed_runs_are_detected(lmp, tmp_path):
    st, rx = simple_bed(n_pile=30, bed_length_m=2e-3, bed_width_m=0.3e-3, seed=1)
    kw = dict(layer_thickness_m=1.3e-4, speed_m_s=0.2, omega_rad_s=5.0, roller_diameter_m=5e-3,
              roller_x0_m=rx, time_step_s=3e-8, dump_every=1000, lammps=lmp)
    write_deck(st, load_material("peek"), tmp_path / "bad", steps=1000, **kw)
    inp = tmp_path / "bad" / "in.pbfwindow"
    inp.write_text(inp.read_text().replace("pair_style granular", "pair_style granular_typo"))
    with pytest.raises(LammpsRunError, match="ERROR"):
        run_lammps(tmp_path / "bad", executable=lmp)
    write_deck(st, load_material("peek"), tmp_path / "slow", steps=50_000_000, **kw)
    with pytest.raises(LammpsRunError, match="timed out"):
        run_lammps(tmp_path / "slow", executable=lmp, timeout_s=3)
    with pytest.raises(InputError, match="not found"):
        read_dump(tmp_path / "slow" / "final.dump", st)


def test_two_ranks_match_one(lmp, tmp_path):
    if not lmp.mpi_enabled:
        pytest.skip(f"serial LAMMPS build ({lmp.mpi})")
    st, rx = simple_bed(n_pile=120, bed_length_m=2e-3, bed_width_m=0.3e-3, seed=2)
    out = {}
    for ranks in (1, 2):
        res = run_spreading(st, load_material("peek"), layer_thickness_m=1.3e-4, speed_m_s=0.2, omega_rad_s=5.0,
                            roller_diameter_m=5e-3, roller_x0_m=rx, time_step_s=3e-8, steps=1500, ranks=ranks,
                            out_dir=tmp_path / f"r{ranks}", timeout_s=120)
        assert res.ranks == ranks
        out[ranks] = res.final_state.position_m
    # same physics on 2 ranks: positions agree to round-off-driven chaos over a short run
    assert np.max(np.abs(out[1] - out[2])) < 1e-8


def test_jkr_collision_matches_builtin_engine(lmp, tmp_path):
    """Cross-validation: the same PEEK JKR collision in pbfwindow.spreading.dem and in LAMMPS."""
    from pbfwindow.spreading.dem import engine as eng
    from pbfwindow.spreading.dem import params
    v, dt = 0.2, 2e-9
    d = eng.Dem([[0.0, 0.25e-3, 1e-3], [2 * R0 + 2e-8, 0.25e-3, 1e-3]], [R0, R0], 1300.0, [0, 0],
                params.pair_table(params.load_dem("peek")), width_m=0.5e-3, time_step_s=dt,
                gravity=[0, 0, 0], walls=eng.Walls(substrate=False))
    d.set_body_velocity(v=np.array([[v / 2, 0, 0], [-v / 2, 0, 0]]))
    d.run(int(4e-6 / dt))
    e_builtin = (d.bv[1, 0] - d.bv[0, 0]) / v
    e_lmp = _collide(lmp, tmp_path, load_material("peek"), v, dt)
    assert abs(e_lmp - e_builtin) / e_builtin < 0.02, (e_lmp, e_builtin)


def test_fibre_clump_slides_as_rigid_body(lmp, tmp_path):
    """A fibre clump (fix rigid/small) lying on the substrate and sliding along its axis keeps
    its shape and decelerates at mu_wall g (Coulomb), mu_wall = 0.1021 (CF-wall)."""
    r, v0, T = 3.5e-6, 0.01, 2e-3
    st = fibre(r, v0)
    write_deck(st, load_material("peek-cf30"), tmp_path, layer_thickness_m=1e-4, speed_m_s=0.0,
               omega_rad_s=0.0, roller_diameter_m=1e-3, roller_x0_m=-5e-3, time_step_s=1e-8,
               steps=int(T / 1e-8), dump_every=int(T / 1e-8), lammps=lmp)
    run_lammps(tmp_path, executable=lmp, timeout_s=300)
    f = read_dump(tmp_path / "final.dump", st)
    p = f.position_m[:4]
    assert np.allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), r, rtol=1e-9)    # rigid
    assert np.allclose(p[:, 2], r, atol=0.01 * r)                                      # lying flat
    assert np.allclose(f.velocity_m_s[:4, 0], f.velocity_m_s[0, 0], rtol=1e-6)        # not spinning
    dv = v0 - f.velocity_m_s[0, 0]
    assert dv == pytest.approx(0.1021 * 9.81 * T, rel=0.03)


def test_fibre_across_periodic_boundary_stays_whole(lmp, tmp_path):
    """A clump straddling y = W is written with image flags and read back in one piece."""
    st = fibre_across_y()
    write_deck(st, load_material("peek-cf30"), tmp_path, layer_thickness_m=1e-4, speed_m_s=0.0,
               omega_rad_s=0.0, roller_diameter_m=1e-3, roller_x0_m=-5e-3, time_step_s=1e-8,
               steps=20000, dump_every=20000, lammps=lmp)
    run_lammps(tmp_path, executable=lmp, timeout_s=300)
    f = read_dump(tmp_path / "final.dump", st)
    p = f.position_m[:4]
    assert np.allclose(np.diff(p[:, 1]), 3.5e-6, rtol=1e-6)          # intact, in order
    assert 0.0 <= p[:, 1].mean() < 2e-4                                # centre inside the box
    assert np.allclose(p[:, 2], 3.5e-6, atol=0.01 * 3.5e-6)
