"""Synthetic particle states with known packing for the layer-analysis tests."""

import numpy as np
import pytest

from pbfwindow.particles import ParticleState


def cubic_lattice_state(r=20e-6, nx=30, ny=9, z_layers=(-1, 5), offset=(0.0, 0.0, 0.0),
                        thickness_cells=3, rho=1300.0, species=None, names=("peek",), meta=None):
    """Simple cubic lattice (spacing 2r) filling a y-periodic box; packing fraction pi/6."""
    a = 2 * r
    ix, iy, iz = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(*z_layers), indexing="ij")
    pos = np.column_stack([ix.ravel(), iy.ravel(), iz.ravel()]) * a + np.asarray(offset)
    n = len(pos)
    sp = np.zeros(n, int) if species is None else species(ix.ravel(), iy.ravel(), iz.ravel())
    dens = np.asarray(rho, float)[sp] if np.ndim(rho) else np.full(n, rho)
    return ParticleState(position_m=pos, radius_m=np.full(n, r), density_kg_m3=dens, species=sp,
                         species_names=names, box_m=(0.0, nx * a, 0.0, ny * a), substrate_z_m=0.0,
                         base_top_m=0.0, layer_thickness_m=thickness_cells * a, meta=meta or {})


@pytest.fixture
def lattice():
    return cubic_lattice_state
