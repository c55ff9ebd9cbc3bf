"""The heterogeneous powder bed: a per-element solid fraction on the thermal mesh.

The homogeneous bed of METHOD 1.3 is the special case s_e = s_ref = 1 - porosity.
From the field the solver derives (docs/mapping.md explains each choice):

* conductivity k_e = k_s(T) ((1 - phi) s_e + phi kd_e), kd_e = min(1, s_e / s_ref):
  unconsolidated powder conducts in proportion to its solid content (the
  homogeneous relation k_s (1 - p) is linear in s = 1 - p); molten material is
  dense, but on the fixed mesh a sparse cell that melts holds only s_e / s_ref
  of a dense cell's mass, so it must not become a full-conductivity slab;
* heat capacity per node c_i = s_i / s_ref times the reference powder's
  (s_i: volume-weighted mean of the adjacent elements, floored so that no node
  has zero capacity): mass is where the particles are;
* attenuation beta(z) = beta_ref s(z) / s_ref: Beer-Lambert extinction in a
  powder is proportional to the particles' projected area per volume, i.e.
  to the solid content at a fixed particle size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError
from .mesh import Mesh
from .source import _GL_W, _GL_X, Beam

#: No node has less than this fraction of the reference powder's heat capacity.
CAPACITY_FLOOR = 0.01


@dataclass(frozen=True)
class BedField:
    """Solid fraction s_e of every element (nx-1, ny-1, nz-1) and the reference s_ref."""

    solid_fraction: np.ndarray
    reference_solid_fraction: float
    info: dict = field(default_factory=dict, compare=False)   # what was mapped (pbfwindow.coupling.mapping)

    def __post_init__(self):
        s = np.ascontiguousarray(self.solid_fraction, dtype=np.float64)
        if s.ndim != 3 or not np.all(np.isfinite(s)) or s.min() < 0.0 or s.max() > 1.0:
            raise InputError("bed solid fraction", f"shape {s.shape}, range "
                             f"[{np.nanmin(s) if s.size else 'n/a'}, {np.nanmax(s) if s.size else 'n/a'}]",
                             "a 3D element array with finite values in [0, 1] (a larger smoothing "
                             "length lowers local peaks)")
        sr = float(self.reference_solid_fraction)
        if not 0.0 < sr <= 1.0:
            raise InputError("reference solid fraction", sr, "must lie in (0, 1]")
        object.__setattr__(self, "solid_fraction", s)
        object.__setattr__(self, "reference_solid_fraction", sr)

    @classmethod
    def uniform(cls, mesh: Mesh, solid_fraction: float) -> BedField:
        nx, ny, nz = mesh.shape
        return cls(np.full((nx - 1, ny - 1, nz - 1), float(solid_fraction)), float(solid_fraction))

    def check_mesh(self, mesh: Mesh) -> None:
        nx, ny, nz = mesh.shape
        if self.solid_fraction.shape != (nx - 1, ny - 1, nz - 1):
            raise InputError("bed solid fraction shape", self.solid_fraction.shape,
                             f"must be the element grid {(nx - 1, ny - 1, nz - 1)}")

    def dense_factor(self) -> np.ndarray:
        """kd_e = min(1, s_e / s_ref): conductivity of the cell once consolidated, per dense k."""
        return np.ascontiguousarray(np.minimum(1.0, self.solid_fraction / self.reference_solid_fraction))

    def node_capacity(self, mesh: Mesh) -> np.ndarray:
        """c_i = s_i / s_ref, s_i the volume-weighted mean of the adjacent elements' s_e (lumped)."""
        self.check_mesh(mesh)
        hx, hy, hz = np.diff(mesh.x), np.diff(mesh.y), np.diff(mesh.z)
        ve = hx[:, None, None] * hy[None, :, None] * hz[None, None, :]
        num = np.zeros(mesh.shape)
        den = np.zeros(mesh.shape)
        sv = self.solid_fraction * ve
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    sl = (slice(a, a + ve.shape[0]), slice(b, b + ve.shape[1]), slice(c, c + ve.shape[2]))
                    num[sl] += sv
                    den[sl] += ve
        cap = num / den / self.reference_solid_fraction
        return np.ascontiguousarray(np.maximum(cap, CAPACITY_FLOOR))

    def column_solid_fraction(self, mesh: Mesh) -> np.ndarray:
        """(nx, ny, nz-1): s of each depth interval seen by node column (i, j), area-weighted
        over the (up to 4) element columns around it."""
        self.check_mesh(mesh)
        hx, hy = np.diff(mesh.x), np.diff(mesh.y)
        ae = hx[:, None] * hy[None, :]
        nx, ny, _ = mesh.shape
        num = np.zeros((nx, ny, self.solid_fraction.shape[2]))
        den = np.zeros((nx, ny, 1))
        sa = self.solid_fraction * ae[:, :, None]
        for a in (0, 1):
            for b in (0, 1):
                num[a:a + nx - 1, b:b + ny - 1] += sa
                den[a:a + nx - 1, b:b + ny - 1, 0] += ae
        return num / den

    def depth_profiles(self, mesh: Mesh, beam: Beam) -> np.ndarray:
        """Ez[i, j, k] = int phi_k(z) beta(z) exp(-tau(z)) dz for every node column.

        beta is piecewise constant per element interval, beta_k = beta_ref s_k / s_ref, and
        tau(z) the optical depth from the surface; 4-point Gauss-Legendre per interval as
        in source.depth_profile (uniform s gives the same profile to round-off).
        """
        z = mesh.z
        beta = beam.attenuation_per_m * self.column_solid_fraction(mesh) / self.reference_solid_fraction
        h = np.diff(z)
        tau0 = np.concatenate([np.zeros(beta.shape[:2] + (1,)), np.cumsum(beta * h, axis=2)[:, :, :-1]], axis=2)
        u = h[None, None, :, None] * _GL_X[None, None, None, :]           # offset inside the interval
        f = beta[..., None] * np.exp(-(tau0[..., None] + beta[..., None] * u)) \
            * (_GL_W[None, None, None, :] * h[None, None, :, None])
        out = np.zeros(beta.shape[:2] + (len(z),))
        out[:, :, :-1] += (f * (1.0 - _GL_X)).sum(axis=3)
        out[:, :, 1:] += (f * _GL_X).sum(axis=3)
        return np.ascontiguousarray(out)
