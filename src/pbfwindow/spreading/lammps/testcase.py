"""A small, quick spreading case for tests and benchmarks of the LAMMPS backend.

Not the production particle factory (pbfwindow.spreading.dem has that): spheres are put on a
jittered lattices (one per layer, spacing 2% above the layer's largest diameter),
so they never overlap and no Python loop per particle is needed; the pile is
loose (solid fraction about 0.25) and compacts under gravity.  A one-sphere-thick layer of fixed spheres on the substrate is the base.
"""

from __future__ import annotations

import math

import numpy as np

from ...errors import InputError, require_positive
from ...particles import ParticleState


def lognormal_radii(rng, n: int, d10: float, d50: float, d90: float) -> np.ndarray:
    """Radii from a log-normal through D10/D50/D90, clipped to [D10, D90] (a test fixture)."""
    sigma = math.log(d90 / d10) / (2.0 * 1.2815515655446004)
    d = np.exp(rng.normal(math.log(d50), sigma, n))
    return 0.5 * np.clip(d, d10, d90)


def simple_bed(*, n_pile: int, bed_length_m: float = 3e-3, bed_width_m: float = 0.5e-3,
               d10_m: float = 23.884e-6, d50_m: float = 46.702e-6, d90_m: float = 84.546e-6,
               density_kg_m3: float = 1300.0, base: bool = True, pile_start_m: float | None = None,
               pile_length_m: float | None = None,
               roller_diameter_m: float = 5e-3, layer_thickness_m: float = 1.3e-4, gap_behind_m: float = 2e-6,
               seed: int = 0,
               species_name: str = "peek") -> tuple[ParticleState, float]:
    """(state, roller_x0_m): a loose pile of n_pile spheres on a fixed base, roller just behind it.

    roller_x0_m puts the roller surface gap_behind_m behind the pile's rearmost sphere at
    every height of the pile (the roller's lowest point at base_top + layer_thickness_m).
    """
    if int(n_pile) != n_pile or n_pile < 1:
        raise InputError("n_pile", n_pile, "must be an integer >= 1")
    L = require_positive("bed_length_m", bed_length_m)
    W = require_positive("bed_width_m", bed_width_m)
    rng = np.random.default_rng(seed)
    s = 1.02 * d90_m                                   # lattice spacing > largest diameter
    ny = max(1, int(W // s))
    sy = W / ny
    parts_pos, parts_r, parts_fixed = [], [], []
    base_top = 0.0
    if base:
        nxb = int(L // s)
        gx, gy = np.meshgrid((np.arange(nxb) + 0.5) * (L / nxb), (np.arange(ny) + 0.5) * sy, indexing="ij")
        rb = lognormal_radii(rng, gx.size, d10_m, d50_m, d90_m)
        slack_x, slack_y = 0.5 * (L / nxb) - rb, 0.5 * sy - rb
        pb = np.column_stack([gx.ravel() + rng.uniform(-1, 1, gx.size) * slack_x,
                              gy.ravel() + rng.uniform(-1, 1, gx.size) * slack_y, rb])
        parts_pos.append(pb); parts_r.append(rb); parts_fixed.append(np.ones(gx.size, bool))
        base_top = float(np.max(2.0 * rb))
    x_start = pile_start_m if pile_start_m is not None else 0.1 * L
    pile_len = pile_length_m if pile_length_m is not None else 0.3 * L
    # layers of a square lattice; each layer's spacing is set by its largest sphere
    # (radii sorted), and the layers are stacked in random order so sizes stay mixed
    rp_all = np.sort(lognormal_radii(rng, n_pile, d10_m, d50_m, d90_m))[::-1]
    layers, k = [], 0
    while k < n_pile:
        sp = 2.04 * rp_all[k]
        nx, nyl = max(1, int(pile_len // sp)), max(1, int(W // sp))
        m = min(nx * nyl, n_pile - k)
        layers.append((sp, nx, nyl, rp_all[k:k + m]))
        k += m
    order = rng.permutation(len(layers))
    pp_list, rp_list, z = [], [], base_top
    for li in order:
        sp, nx, nyl, rl = layers[li]
        syl = W / nyl
        cells = rng.permutation(nx * nyl)[:len(rl)]
        ix, iy = cells // nyl, cells % nyl
        slack_x = 0.5 * sp - rl
        slack_y = np.clip(0.5 * syl - rl, 0.0, None)
        pp_list.append(np.column_stack([x_start + (ix + 0.5) * sp + rng.uniform(-1, 1, len(rl)) * slack_x,
                                        (iy + 0.5) * syl + rng.uniform(-1, 1, len(rl)) * slack_y,
                                        z + 0.5 * sp + rng.uniform(-1, 1, len(rl)) * slack_x]))
        rp_list.append(rl)
        z += sp
    pp, rp = np.vstack(pp_list), np.concatenate(rp_list)
    parts_pos.append(pp); parts_r.append(rp); parts_fixed.append(np.zeros(n_pile, bool))
    pos, r, fixed = np.vstack(parts_pos), np.concatenate(parts_r), np.concatenate(parts_fixed)
    Rr = 0.5 * roller_diameter_m
    z_axis = base_top + layer_thickness_m + Rr
    dz = np.clip(z_axis - pp[:, 2], 0.0, None)
    reach = np.sqrt(np.clip((Rr + rp) ** 2 - dz**2, 0.0, None))   # axis-to-centre x distance at contact
    roller_x0 = float(np.min(pp[:, 0] - reach)) - gap_behind_m
    st = ParticleState(position_m=pos, radius_m=r, density_kg_m3=density_kg_m3, fixed=fixed,
                       species_names=(species_name,), box_m=(0.0, L, 0.0, W), substrate_z_m=0.0,
                       base_top_m=base_top, meta={"generator": "pbfwindow.spreading.lammps.simple_bed", "seed": seed})
    return st, roller_x0
