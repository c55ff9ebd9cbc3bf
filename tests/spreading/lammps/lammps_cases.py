"""Small two-sphere and fibre cases shared by the LAMMPS backend tests."""

from __future__ import annotations

import copy

import numpy as np

from pbfwindow.materials import load_material
from pbfwindow.particles import ParticleState


def material_with(key="peek", **pair_updates):
    """A copy of a built-in material with pair entries changed, e.g. {'peek-peek': {...}}."""
    mat = load_material(key)
    dem = copy.deepcopy(mat.dem)
    for pair, upd in pair_updates.items():
        dem["pairs"][pair.replace("_", "-")].update(upd)
    return mat.model_copy(update={"dem": dem})


def two_spheres(radius=23.35e-6, gap=0.05e-6, v=0.2, z=1e-3, fixed_first=False, density=1300.0):
    """Two equal spheres on the x axis approaching each other at relative speed v."""
    x1 = 1e-3
    x2 = x1 + 2 * radius + gap
    vel = np.array([[0.5 * v, 0, 0], [-0.5 * v, 0, 0]])
    fixed = np.array([fixed_first, False])
    if fixed_first:
        vel = np.array([[0, 0, 0], [-v, 0, 0]])
    return ParticleState(position_m=[[x1, 2e-4, z], [x2, 2e-4, z]], radius_m=[radius, radius],
                         density_kg_m3=density, velocity_m_s=vel, fixed=fixed, box_m=(0.0, 3e-3, 0.0, 5e-4))


def fibre(z, v0):
    """A 4-sphere carbon-fibre clump (7 um spheres, overlapping by half) along x."""
    r = 3.5e-6
    pos = [[1e-3 + k * r, 1e-4, z] for k in range(4)] + [[2.5e-3, 1e-4, 20e-6]]
    return ParticleState(position_m=pos, radius_m=[r] * 4 + [20e-6], density_kg_m3=[1780.0 * 0.75] * 4 + [1300.0],
                         clump_id=np.array([0, 0, 0, 0, -1]), species=np.array([1, 1, 1, 1, 0]),
                         species_names=("peek", "cf"), box_m=(0.0, 3e-3, 0.0, 2e-4),
                         velocity_m_s=np.array([[v0, 0, 0]] * 4 + [[0, 0, 0]]))


def fibre_across_y(width=2e-4):
    """A 4-sphere fibre along y that straddles the periodic boundary y = width (unwrapped)."""
    r = 3.5e-6
    pos = [[1e-3, width - 1.2 * r + k * r, r] for k in range(4)] + [[2.5e-3, 1e-4, 20e-6]]
    return ParticleState(position_m=pos, radius_m=[r] * 4 + [20e-6], density_kg_m3=[1780.0 * 0.75] * 4 + [1300.0],
                         clump_id=np.array([0, 0, 0, 0, -1]), species=np.array([1, 1, 1, 1, 0]),
                         species_names=("peek", "cf"), box_m=(0.0, 3e-3, 0.0, width))
