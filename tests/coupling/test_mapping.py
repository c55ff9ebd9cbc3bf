"""Particles -> solid-fraction field (pbfwindow.coupling.mapping): uniformity, exact volumes, conservation."""

import csv
import json

import numpy as np
import pytest

from pbfwindow.cli.main import main
from pbfwindow.errors import InputError
from pbfwindow.coupling.mapping import layer_spheres, solid_fraction_field
from pbfwindow.particles import ParticleState
from pbfwindow.sintering.thermal.mesh import Mesh

A = 50e-6          # lattice spacing = sphere diameter
T_LAYER = 4 * A    # four sphere rows fill the roller gap
W = 10 * A         # DEM bed width (periodic in y)
S_REF = 0.32


def cubic_layer(nx=40, base_top=1e-3, extra=None, a=A, d=None):
    """Simple cubic lattice of touching spheres (spacing a) filling [base_top, base_top + 4a],
    10 a wide in y: packing pi/6 (pi d^3 / 6 a^3 for spheres of diameter d < a)."""
    xs = (np.arange(nx) + 0.5) * a
    ys = (np.arange(10) + 0.5) * a
    zs = base_top + (np.arange(4) + 0.5) * a
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    rad = np.full(len(pos), (a if d is None else d) / 2)
    fixed = np.zeros(len(pos), dtype=bool)
    if extra is not None:  # (positions, radii, fixed)
        pos = np.vstack([pos, extra[0]])
        rad = np.concatenate([rad, extra[1]])
        fixed = np.concatenate([fixed, extra[2]])
    return ParticleState(position_m=pos, radius_m=rad, density_kg_m3=1300.0, fixed=fixed,
                         box_m=(0.0, nx * a, 0.0, 10 * a), base_top_m=base_top, layer_thickness_m=4 * a)


def box_mesh(ny_periods=4, dz=A):
    """Uniform elements; y spans exactly ny_periods bed widths (the conservation case)."""
    z = np.concatenate([np.arange(0.0, T_LAYER + 1e-12, dz), [T_LAYER + 1e-4, T_LAYER + 3e-4]])
    return Mesh(x=np.linspace(-1e-3, 3e-3, 81), y=np.linspace(-0.5 * ny_periods * W, 0.5 * ny_periods * W,
                                                                 10 * ny_periods + 1),
                z=z, fine_spacing_m=(5e-5, 5e-5, dz))


def test_uniform_packing_maps_to_its_packing_fraction():
    st = cubic_layer()
    mesh = box_mesh()
    bed = solid_fraction_field(st, mesh, S_REF, x_window_m=(0.0, 40 * A))
    s = bed.solid_fraction
    xw = bed.info["thermal_x_window_m"]
    xm = 0.5 * (mesh.x[1:] + mesh.x[:-1])
    interior = (xm > xw[0] + 10 * A) & (xm < xw[1] - 10 * A)   # 10 smoothing lengths from the window ends
    np.testing.assert_allclose(s[interior][:, :, :4], np.pi / 6, rtol=1e-11)
    # below the layer: the reference powder, nothing of the layer reaches there
    np.testing.assert_allclose(s[:, :, 4:], S_REF, rtol=1e-12)
    # conservation: y spans exactly 4 periods -> 4 x the layer's solid volume, to round-off
    ve = np.einsum("i,j,k->ijk", *(np.diff(c) for c in (mesh.x, mesh.y, mesh.z)))
    layer_vol = np.sum(4.0 / 3.0 * np.pi * st.radius_m**3)
    mapped = np.sum((s - S_REF * (mesh.z[:-1] >= T_LAYER - 1e-15)[None, None, :]) * ve, where=True)
    inside = (xm >= xw[0]) & (xm <= xw[1])
    mapped_window = np.sum(((s - np.where(mesh.z[:-1] >= T_LAYER - 1e-15, S_REF, 0.0)) * ve)[inside])
    assert mapped_window == pytest.approx(4.0 * layer_vol, rel=1e-12)
    assert bed.info["mapped_volume_m3"] == pytest.approx(4.0 * layer_vol, rel=1e-12)
    assert bed.info["window_layer_solid_fraction"] == pytest.approx(np.pi / 6, rel=1e-12)
    # outside the window: the window's mean of the same depth row
    np.testing.assert_allclose(s[~inside][:, :, :4], np.pi / 6, rtol=1e-12)
    assert mapped > mapped_window  # and the outside is filled (sanity of the test's own sum)


def test_depth_split_is_exact_spherical_segments():
    """One sphere straddling three intervals: each gets the analytic cap-difference volume."""
    r = 0.7 * A
    extra = (np.array([[0.3e-3, 0.25 * W, 1e-3 + T_LAYER - 1.3 * A]]), np.array([r]), np.array([False]))
    st = ParticleState(position_m=extra[0], radius_m=extra[1], density_kg_m3=1300.0,
                       box_m=(0.0, 2e-3, 0.0, W), base_top_m=1e-3, layer_thickness_m=T_LAYER)
    mesh = box_mesh()
    bed = solid_fraction_field(st, mesh, S_REF, x_window_m=(0.0, 2e-3), smoothing_m=A)
    ve = np.einsum("i,j,k->ijk", *(np.diff(c) for c in (mesh.x, mesh.y, mesh.z)))
    ref_part = np.where(mesh.z[:-1] >= T_LAYER - 1e-15, S_REF, 0.0)[None, None, :]
    xm = 0.5 * (mesh.x[1:] + mesh.x[:-1])
    xw = bed.info["thermal_x_window_m"]
    inside = (xm >= xw[0]) & (xm <= xw[1])
    per_row = (((bed.solid_fraction - ref_part) * ve)[inside]).sum(axis=(0, 1)) / 4.0  # 4 y periods

    def cap(h):  # volume of a cap of height h, clipped to [0, 2r]
        h = np.clip(h, 0.0, 2 * r)
        return np.pi * h * h * (3 * r - h) / 3.0

    zc = 1.3 * A
    edges = mesh.z
    expect = cap(edges[1:] - (zc - r)) - cap(edges[:-1] - (zc - r))
    np.testing.assert_allclose(per_row, expect, rtol=1e-10, atol=1e-12 * expect.max())
    assert per_row.sum() == pytest.approx(4.0 / 3.0 * np.pi * r**3, rel=1e-12)


def test_protruding_sphere_keeps_its_volume():
    r = A
    st = ParticleState(position_m=np.array([[0.3e-3, 0.0, 1e-3 + T_LAYER + 0.5 * A]]), radius_m=np.array([r]),
                       density_kg_m3=1300.0, box_m=(0.0, 2e-3, 0.0, W), base_top_m=1e-3,
                       layer_thickness_m=T_LAYER)
    bed = solid_fraction_field(st, box_mesh(), S_REF, x_window_m=(0.0, 2e-3), smoothing_m=A)
    assert bed.info["mapped_volume_m3"] == pytest.approx(4 * 4.0 / 3.0 * np.pi * r**3, rel=1e-12)


def test_fixed_base_spheres_are_not_layer():
    base = (np.array([[0.3e-3, 0.1e-3, 1e-3 - A / 2]]), np.array([A / 2]), np.array([True]))
    st = cubic_layer(extra=base)
    assert len(layer_spheres(st)) == st.n - 1


def test_bad_inputs():
    st = cubic_layer()
    with pytest.raises(InputError):
        solid_fraction_field(st, box_mesh(), 1.5)
    with pytest.raises(InputError):
        solid_fraction_field(st, box_mesh(), S_REF, smoothing_m=-1.0)
    flat = ParticleState(position_m=st.position_m, radius_m=st.radius_m, density_kg_m3=1300.0,
                         box_m=(0.0, 1e-3, 0.0, 0.0), base_top_m=1e-3, layer_thickness_m=T_LAYER)
    with pytest.raises(InputError):
        solid_fraction_field(flat, box_mesh(), S_REF)


def test_cli_sinter_on_a_layer(tmp_path):
    """`pbfwindow sinter --layer`: one point on a mapped synthetic layer writes the new columns."""
    a = 32.5e-6  # t = 0.13 mm
    from pbfwindow.materials import load_material
    s_ref = 1.0 - load_material("peek").porosity
    st = cubic_layer(nx=80, base_top=0.0, a=a, d=a * (6 * s_ref / np.pi) ** (1 / 3))  # packing = s_ref
    st.meta = {"spread_start_x_m": 0.0, "spread_end_x_m": 80 * a}
    path = st.save(tmp_path / "layer.npz")
    pts = tmp_path / "p.csv"
    pts.write_text("power_W,speed_mm_s\n12,3000\n20,3000\n25,2000\n16,1000\n")
    out = tmp_path / "o"
    assert main(["sinter", "--layer", str(path), "--points", str(pts), "--out", str(out), "--mesh", "0.05,0.05,0.05",
                 "--quiet"]) == 0
    with open(out / "melt_pools.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and all(float(r["depth_mm"]) > 0 for r in rows)
    assert 0.0 <= float(rows[0]["lack_of_fusion_fraction"]) <= 1.0
    meta = json.loads((out / "sinter.json").read_text())
    assert meta["settings"]["layer_thickness_m"] == pytest.approx(4 * a)
    assert meta["layer_state"] == str(path)


def test_mapped_bare_strip_deepens_the_pool_there():
    """End to end: a lattice layer (packing = s_ref) with a 0.2 mm bare strip across the track,
    mapped onto the track's mesh: the pool reaches deeper under the strip (the beam falls on
    the powder below the layer; thermal/test_bed_field.py has the physics) and not elsewhere."""
    from pbfwindow.materials import load_material
    from pbfwindow.sintering.melt_pool import section_extents
    from pbfwindow.sintering.track import SinteringSettings, simulate_track, track_setup
    peek = load_material("peek")
    s_ref = 1.0 - peek.porosity
    a = 32.5e-6
    st = cubic_layer(nx=60, base_top=0.0, a=a, d=a * (6 * s_ref / np.pi) ** (1 / 3))
    x = st.position_m[:, 0]
    keep = (x < 0.9e-3) | (x > 1.1e-3)
    st = ParticleState(position_m=st.position_m[keep], radius_m=st.radius_m[keep], density_kg_m3=1300.0,
                       box_m=st.box_m, base_top_m=0.0, layer_thickness_m=4 * a)
    s = SinteringSettings(track_length_m=1.8e-3)
    mp0, _ = simulate_track(peek, 20.0, 3000.0, s)
    # DEM window [0.4, 1.6] mm -> centred on the track (mesh middle 0.9 mm): strip at ~0.9 mm
    props, _, _, mesh, _ = track_setup(peek, 20.0, 3000.0, s)
    bed = solid_fraction_field(st, mesh, s_ref, x_window_m=(0.4e-3, 1.6e-3))
    mp, res = simulate_track(peek, 20.0, 3000.0, s, bed=bed)
    assert abs(res.energy["relative_imbalance"]) < 1e-9
    j0 = int(np.argmin(np.abs(mesh.y)))
    lo = bed.info["thermal_x_window_m"][0] - 0.4e-3   # thermal x of DEM x = 0
    depth = {i: section_extents(mesh.y, mesh.z, res.T_peak_C[i], props.melt_end_C, j0)[1]
             for i in range(len(mesh.x)) if 0.7e-3 <= mesh.x[i] <= 1.1e-3}
    in_strip = [d for i, d in depth.items() if 0.95e-3 < mesh.x[i] - lo < 1.05e-3]
    off_strip = [d for i, d in depth.items() if abs(mesh.x[i] - lo - 1.0e-3) > 0.17e-3]
    assert in_strip and off_strip
    assert min(in_strip) > 1.4 * max(off_strip)
    assert min(in_strip) > 1.4 * mp0.depth_m
    # away from the strip the lattice (packing = s_ref) gives the homogeneous pool
    assert np.mean(off_strip) == pytest.approx(mp0.depth_m, rel=0.03)
    assert mp.depth_sd_m > 10 * mp0.depth_sd_m


def test_overfull_cells_are_capped_and_the_column_keeps_its_volume():
    """A cluster denser than solid in one cell (small smoothing, sunk spheres on the base
    powder) is clipped to s <= 1 with the excess moved down its column: volume conserved."""
    rng = np.random.default_rng(3)
    base_top, t = 1e-3, 2 * A
    n = 400
    pos = np.column_stack([rng.uniform(1.0e-3, 1.02e-3, n), rng.uniform(0.0, A, n),
                           base_top + t - rng.uniform(0.5 * A, 2.5 * A, n)])  # half below depth t
    st = ParticleState(position_m=pos, radius_m=np.full(n, 0.2 * A), density_kg_m3=np.full(n, 1300.0),
                       box_m=(0.0, 2e-3, 0.0, W), base_top_m=base_top, layer_thickness_m=t)
    mesh = box_mesh(ny_periods=1)
    bed = solid_fraction_field(st, mesh, S_REF, x_window_m=(0.0, 2e-3), smoothing_m=0.05 * A)
    s = bed.solid_fraction
    assert s.max() <= 1.0 and s.min() >= 0.0
    assert bed.info["capped_volume_m3"] > 0  # the case does overflow without the cap
    hx, hy, hz = np.diff(mesh.x), np.diff(mesh.y), np.diff(mesh.z)
    ve = hx[:, None, None] * hy[None, :, None] * hz[None, None, :]
    ref = S_REF * np.clip((mesh.z[1:] - np.maximum(mesh.z[:-1], t)) / hz, 0.0, 1.0)
    a, b = (int(np.searchsorted(mesh.x, v)) for v in bed.info["thermal_x_window_m"])
    total = ((s - ref[None, None, :]) * ve)[a:b].sum()
    assert total == pytest.approx(n * 4 / 3 * np.pi * (0.2 * A) ** 3, rel=1e-10)
    assert s[a:b, :, 1].max() == pytest.approx(1.0)  # the cell that overflowed is full


def test_mapped_layer_scaled_by_the_hand_off():
    """solid_fraction_scale (coupling.handoff): the layer's solid volume counts that many times."""
    st = cubic_layer()
    mesh = box_mesh()
    one = solid_fraction_field(st, mesh, S_REF, x_window_m=(0.0, 40 * A))
    half = solid_fraction_field(st, mesh, S_REF, x_window_m=(0.0, 40 * A), solid_fraction_scale=0.5)
    assert half.info["mapped_volume_m3"] == pytest.approx(0.5 * one.info["mapped_volume_m3"], rel=1e-12)
    np.testing.assert_allclose(half.solid_fraction[:, :, :4], 0.5 * one.solid_fraction[:, :, :4], rtol=1e-12)
    np.testing.assert_allclose(half.solid_fraction[:, :, 4:], S_REF, rtol=1e-12)
