"""Deck writing, dump reading and LAMMPS detection without a LAMMPS executable."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from lammps_cases import fibre, fibre_across_y, material_with

from pbfwindow.errors import InputError
from pbfwindow.spreading.lammps import read_dump, simple_bed, write_deck
from pbfwindow.spreading.lammps.contact import (
    effective_modulus,
    effective_shear_modulus,
    tsuji_input_for_edem,
)
from pbfwindow.spreading.lammps.deck import COMPLETE_MARK, DUMP_COLUMNS
from pbfwindow.spreading.lammps.detect import LammpsInfo, LammpsRules, find_lammps, parse_help
from pbfwindow.spreading.lammps.run import parse_dump
from pbfwindow.materials import load_material
from pbfwindow.particles import ParticleState

KW = dict(layer_thickness_m=1.3e-4, speed_m_s=0.2, omega_rad_s=5.0, roller_diameter_m=5e-3,
          time_step_s=1.8e-8, steps=2000, dump_every=500)


@pytest.fixture(scope="module")
def bed():
    return simple_bed(n_pile=200, bed_length_m=2e-3, bed_width_m=0.3e-3, seed=4)


def _deck(tmp_path, bed, version, **kw):
    st, rx = bed
    p = write_deck(st, load_material("peek"), tmp_path, roller_x0_m=rx, lammps_version=version, **{**KW, **kw})
    return p, p.read_text(), json.loads((tmp_path / "deck.json").read_text())


def _read_data(path):
    lines = path.read_text().splitlines()
    i = lines.index("Atoms # sphere")
    j = lines.index("Velocities")
    atoms = np.array([ln.split() for ln in lines[i + 1:j] if ln.strip()], dtype=float)
    return atoms      # id type diameter density x y z ix iy iz


@pytest.mark.parametrize("version", ["2021-09-29", "2025-07-22"])
def test_deck_coefficients_follow_the_formulas(tmp_path, bed, version):
    st, rx = bed
    p, text, meta = _deck(tmp_path, bed, version)
    E = effective_modulus(2 * 1e8 * 1.38, 0.38)
    G = effective_shear_modulus(1e8, 0.38)
    Ew = effective_modulus(2 * 1e8 * 1.38, 0.38, 2 * 1e8 * 1.25, 0.25)
    Gw = effective_shear_modulus(1e8, 0.38, 1e8, 0.25)
    pcs = re.findall(r"^pair_coeff (\d+) (\d+) (.*)$", text, re.MULTILINE)
    nt = meta["types"]
    assert len(pcs) == nt * (nt + 1) // 2 and 2 <= nt <= 4
    for i, j, kw in pcs:
        k = kw.split()
        assert k[0] == "jkr" and float(k[1]) == pytest.approx(2 * E, rel=1e-9)
        assert float(k[3]) == 0.0 and float(k[4]) == pytest.approx(0.0025)
        t = k.index("tangential")
        assert k[t + 1] == "mindlin" and float(k[t + 2]) == pytest.approx(8 * G, rel=1e-9)
        assert float(k[t + 4]) == 0.4689
        r = k.index("rolling")
        Ri = meta["type_table"][int(i) - 1]["R_rep_m"]
        Rj = meta["type_table"][int(j) - 1]["R_rep_m"]
        assert float(k[r + 4]) == pytest.approx(0.1305 * (Ri + Rj) ** 2 / (2 * Ri * Rj), rel=1e-8)
        assert k[k.index("damping") + 1] == ("tsuji" if version.startswith("2021") else "viscoelastic")
    walls = re.findall(r"^fix (sub|rol)\d+ mob\d+ (wall/gran(?:/region)?) granular (.*)$", text, re.MULTILINE)
    assert len(walls) == 2 * nt
    for kind, style, kw in walls:
        k = kw.split()
        assert k[0] == "hertz/material" and float(k[1]) == pytest.approx(2 * Ew, rel=1e-9) and k[3] == "0.0"
        d = k[k.index("damping") + 1]
        if version.startswith("2021"):
            assert d == "tsuji" and float(k[2]) == pytest.approx(tsuji_input_for_edem(0.2730, False), rel=1e-9)
        else:
            assert d == "coeff_restitution" and float(k[2]) == 0.2730
        assert float(k[k.index("mindlin") + 1]) == pytest.approx(8 * Gw, rel=1e-9)
        assert float(k[k.index("mindlin") + 3]) == 0.1429
        if kind == "rol":
            assert style == "wall/gran/region" and k[-2:] == ["region", "roller"]
        else:
            assert style == "wall/gran" and k[-3:] == ["zplane", "0", "NULL"]
    # roller: lowest point at base_top + t, +x at u, angular velocity (0, -omega, 0)
    zc = st.base_top_m + 1.3e-4 + 2.5e-3
    m = re.search(r"^region roller cylinder y (\S+) (\S+) (\S+) INF INF side out move v_rx NULL NULL "
                  r"rotate v_rth (\S+) 0.0 (\S+) 0 1 0 units box$", text, re.MULTILINE)
    assert m and float(m.group(1)) == pytest.approx(rx) and float(m.group(2)) == pytest.approx(zc)
    assert float(m.group(3)) == 2.5e-3 and float(m.group(5)) == pytest.approx(zc)
    assert "variable rx equal 0.2*" in text and "variable rth equal -5*" in text
    assert "boundary f p fm" in text and "fix hold base freeze" in text and "fix integ mobile nve/sphere" in text
    assert re.search(r"^dump traj all custom 500 dump/traj\.\*\.dump id type x y z radius vx vy vz iy$", text, re.MULTILINE)
    assert text.strip().endswith(f"print '{COMPLETE_MARK} step $(step)'")


def test_data_file_round_trip(tmp_path, bed):
    st, rx = bed
    _, text, meta = _deck(tmp_path, bed, "2025-07-22")
    atoms = _read_data(tmp_path / "data.particles")
    assert atoms.shape == (st.n, 10) and np.all(atoms[:, 7:] == 0)
    assert np.array_equal(atoms[:, 0], np.arange(1, st.n + 1))
    assert np.allclose(atoms[:, 2], 2 * st.radius_m, rtol=1e-11)
    assert np.allclose(atoms[:, 4:7], st.position_m, rtol=1e-11, atol=1e-15)
    # every sphere's type is the size bin that holds it
    tab = meta["type_table"]
    assert all(abs(math.log(tab[int(t) - 1]["R_rep_m"] / r)) < 0.5 for t, r in zip(atoms[:, 1], st.radius_m))
    ids = [ln for ln in text.splitlines() if ln.startswith("group base id")]
    assert ids == [f"group base id 1:{int(st.fixed.sum())}"]
    assert meta["final_step"] == 2000 and meta["n_fixed"] == int(st.fixed.sum())


def test_settle_stage_keeps_roller_still(tmp_path, bed):
    _, text, meta = _deck(tmp_path, bed, "2025-07-22", settle_steps=300)
    assert "variable rx equal 0.2*0.5*(step-300+abs(step-300))*dt" in text
    assert text.index("run 300") < text.index("run 2000") and meta["final_step"] == 2300


def test_ranks_are_balanced_by_particle_count(tmp_path, bed):
    """The pile sits at one end of the bed: the deck cuts the ranks' domains by recursive
    bisection of the particles (and rebalances as the pile moves), not into slabs of x."""
    _, text, _ = _deck(tmp_path, bed, "2025-07-22")
    lines = text.splitlines()
    assert lines.index("comm_style tiled") < next(i for i, x in enumerate(lines) if x.startswith("read_data"))
    assert "balance 1.1 rcb" in lines
    assert any(x.startswith("fix bal all balance ") and x.endswith(" 1.1 rcb") for x in lines)
    assert text.index("balance 1.1 rcb") < text.index("run 2000")


def test_bad_input(tmp_path, bed):
    st, rx = bed
    mat = load_material("peek")
    with pytest.raises(InputError, match="roller"):
        write_deck(st, mat, tmp_path, roller_x0_m=rx + 1e-3, lammps_version="2025-07-22", **KW)
    with pytest.raises(InputError, match="species"):
        write_deck(ParticleState(**{**st.__dict__, "species_names": ("pa12",)}), mat, tmp_path,
                   roller_x0_m=rx, lammps_version="2025-07-22", **KW)
    with pytest.raises(InputError, match="steps"):
        write_deck(st, mat, tmp_path, roller_x0_m=rx, lammps_version="2025-07-22", **{**KW, "steps": 0})
    with pytest.raises(InputError, match="lammps_version"):
        write_deck(st, mat, tmp_path, roller_x0_m=rx, lammps_version="Sep 2021", **KW)
    sticky = material_with(peek_wall={"surface_energy_J_m2": 0.005})
    with pytest.raises(InputError, match="wall"):
        write_deck(st, sticky, tmp_path, roller_x0_m=rx, lammps_version="2021-09-29", **KW)


def _write_dump(path, st, step, n_rows=None, bad=False):
    ids = np.arange(1, st.n + 1)
    arr = np.column_stack([ids, np.ones(st.n), st.position_m + 1e-7, st.radius_m, np.full((st.n, 3), 0.01)])
    if bad:
        arr[3, 2] = np.nan
    n_rows = st.n if n_rows is None else n_rows
    head = (f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{st.n}\nITEM: BOX BOUNDS ff pp fm\n"
            f"0 2e-3\n0 3e-4\n0 1e-3\nITEM: ATOMS {' '.join(DUMP_COLUMNS)}\n")
    body = "\n".join(" ".join(f"{v:.10g}" for v in row) for row in arr[:n_rows])
    path.write_text(head + body + "\n")


def test_read_dump_round_trip_and_completeness(tmp_path, bed):
    st, rx = bed
    _deck(tmp_path, bed, "2025-07-22")
    _write_dump(tmp_path / "final.dump", st, 2000)
    f = read_dump(tmp_path / "final.dump", st)
    assert f.n == st.n and np.allclose(f.position_m, st.position_m + 1e-7, rtol=1e-9)
    assert np.array_equal(f.fixed, st.fixed) and np.allclose(f.velocity_m_s, 0.01)
    assert not f.complete                                      # no log with the completion mark
    (tmp_path / "log.lammps").write_text(f"...\n{COMPLETE_MARK} step 2000\n")
    assert read_dump(tmp_path / "final.dump", st).complete
    _write_dump(tmp_path / "mid.dump", st, 1000)
    assert not read_dump(tmp_path / "mid.dump", st).complete  # not the last step
    # lost atoms: dropped and counted
    lost = ParticleState(**st.__dict__)
    _write_dump(tmp_path / "lost.dump", st, 2000)
    text = (tmp_path / "lost.dump").read_text().splitlines()
    text[3] = str(st.n - 1)
    (tmp_path / "lost.dump").write_text("\n".join(text[:-1]) + "\n")
    g = read_dump(tmp_path / "lost.dump", lost)
    assert g.n == st.n - 1 and g.meta["particles_lost"] == 1


def test_malformed_dumps_are_rejected(tmp_path, bed):
    st, _ = bed
    _write_dump(tmp_path / "t.dump", st, 2000, n_rows=st.n - 5)
    with pytest.raises(InputError, match="truncated"):
        read_dump(tmp_path / "t.dump", st)
    _write_dump(tmp_path / "n.dump", st, 2000, bad=True)
    with pytest.raises(InputError, match="non-finite"):
        read_dump(tmp_path / "n.dump", st)
    (tmp_path / "h.dump").write_text("ITEM: TIMESTEP\n20")
    with pytest.raises(InputError, match="header"):
        parse_dump(tmp_path / "h.dump")
    _write_dump(tmp_path / "cut.dump", st, 2000)
    raw = (tmp_path / "cut.dump").read_text()
    (tmp_path / "cut.dump").write_text(raw[: len(raw) - 30])   # last row cut mid-line
    with pytest.raises(InputError):
        read_dump(tmp_path / "cut.dump", st)
    other, _ = simple_bed(n_pile=200, bed_length_m=2e-3, bed_width_m=0.3e-3, seed=99)
    _write_dump(tmp_path / "o.dump", st, 2000)
    with pytest.raises(InputError, match="radii"):
        read_dump(tmp_path / "o.dump", other)


HELP_2021 = """
Large-scale Atomic/Molecular Massively Parallel Simulator - 29 Sep 2021 - Update 2

MPI v3.1: Open MPI v4.1.4, package: Debian OpenMPI

Installed packages:

ASPHERE BODY GRANULAR KSPACE
MOLECULE RIGID

List of individual style options
"""


def test_parse_help_and_rules():
    version, date, packages, mpi = parse_help(HELP_2021)
    assert version == "29 Sep 2021 - Update 2" and date.isoformat() == "2021-09-29"
    assert packages == ("ASPHERE", "BODY", "GRANULAR", "KSPACE", "MOLECULE", "RIGID")
    assert mpi.startswith("MPI v3.1: Open MPI")
    r = LammpsRules.for_date(date)
    assert not r.tsuji_has_sqrt2 and r.jkr_allows_tsuji and r.wall_E_bug and not r.wall_jkr_safe
    r25 = LammpsRules.for_date(date.replace(year=2025, month=7, day=22))
    assert r25.has_coeff_restitution and not r25.jkr_allows_tsuji
    info = LammpsInfo(path="/x/lmp", version=version, date=date, packages=("KSPACE",), mpi="MPI STUBS",
                      rules=r)
    assert not info.mpi_enabled
    with pytest.raises(InputError, match="GRANULAR"):
        info.require("GRANULAR", "pair granular")
    with pytest.raises(InputError, match="lmp -h"):
        parse_help("bash: lmp: command not found")


def test_missing_lammps_is_a_clear_input_error(tmp_path):
    with pytest.raises(InputError, match="apt-get install lammps"):
        find_lammps(str(tmp_path / "no-such-lmp"))
    fake = tmp_path / "lmp"
    fake.write_text("#!/bin/sh\necho 'Large-scale Atomic/Molecular Massively Parallel Simulator - 2 Aug 2023'\n"
                    "echo\necho 'Installed packages:'\necho\necho 'KSPACE MOLECULE'\necho\n")
    fake.chmod(0o755)
    with pytest.raises(InputError, match="lacks the GRANULAR package"):
        find_lammps(str(fake))


def test_fibre_clumps_become_rigid_bodies(tmp_path):
    st = fibre(3.5e-6, 0.0)
    p = write_deck(st, load_material("peek-cf30"), tmp_path, layer_thickness_m=1e-4, speed_m_s=0.0,
                   omega_rad_s=0.0, roller_diameter_m=1e-3, roller_x0_m=-5e-3, time_step_s=1e-8, steps=10,
                   dump_every=10, lammps_version="2025-07-22")
    text = p.read_text()
    for line in ("fix mols all property/atom mol ghost yes", "read_data data.particles fix mols NULL Molecules",
                 "group clumps molecule > 0", "neigh_modify exclude molecule/intra clumps",
                 "fix integ free nve/sphere", "fix rig clumps rigid/small molecule"):
        assert line in text.splitlines()
    data = (tmp_path / "data.particles").read_text().split("Molecules\n\n")[1].split()
    assert np.array_equal(np.array(data, dtype=int).reshape(-1, 2)[:, 1], [1, 1, 1, 1, 0])
    fixed = ParticleState(**{**st.__dict__, "fixed": np.array([True, False, False, False, False])})
    with pytest.raises(InputError, match="clumps"):
        write_deck(fixed, load_material("peek-cf30"), tmp_path, layer_thickness_m=1e-4, speed_m_s=0.0,
                   omega_rad_s=0.0, roller_diameter_m=1e-3, roller_x0_m=-5e-3, time_step_s=1e-8, steps=10,
                   dump_every=10, lammps_version="2025-07-22")


def test_clump_across_periodic_boundary_gets_image_flags(tmp_path):
    st = fibre_across_y()
    write_deck(st, load_material("peek-cf30"), tmp_path, layer_thickness_m=1e-4, speed_m_s=0.0,
               omega_rad_s=0.0, roller_diameter_m=1e-3, roller_x0_m=-5e-3, time_step_s=1e-8, steps=10,
               dump_every=10, lammps_version="2021-09-29")
    atoms = _read_data(tmp_path / "data.particles")
    y, iy = atoms[:4, 5], atoms[:4, 8]
    assert np.all((y >= 0) & (y < 2e-4))
    yu = y + iy * 2e-4                       # unwrapped by the image flags LAMMPS reads
    assert np.allclose(np.diff(yu), 3.5e-6, rtol=1e-9) and 0.0 <= yu.mean() < 2e-4
    assert set(iy.tolist()) == {-1.0, 0.0}   # centre wrapped into the box, first sphere below 0
    # a dump that wraps each sphere separately is put back together by read_dump
    rows = np.column_stack([np.arange(1, 6), np.ones(5), atoms[:, 4:7], st.radius_m, np.zeros((5, 3)), atoms[:, 8]])
    head = ("ITEM: TIMESTEP\n10\nITEM: NUMBER OF ATOMS\n5\nITEM: BOX BOUNDS ff pp fm\n0 3e-3\n0 2e-4\n0 1e-3\n"
            "ITEM: ATOMS id type x y z radius vx vy vz iy\n")
    (tmp_path / "w.dump").write_text(head + "\n".join(" ".join(f"{v:.12g}" for v in r) for r in rows) + "\n")
    f = read_dump(tmp_path / "w.dump", st)
    assert np.allclose(np.diff(f.position_m[:4, 1]), 3.5e-6, rtol=1e-6)
