"""Graded structured hexahedral meshes around a scan path.

Coordinates: x, y in the bed plane, z is the DEPTH below the bed surface
(z = 0 is the irradiated top face, z grows downward), as in METHOD 3.2.
The mesh is the tensor product of three graded 1D axes: uniform spacing h in
the fine window around the scan path, then cells growing geometrically (ratio
`growth`) out to the domain boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError, require_positive
from ...limits import check as check_bound

#: Fine-mesh spacings (dx, dy, dz) in metres.  'reference' is METHOD 3.4's mesh;
#: 'converged' is fine enough that w, d, T_max change < 0.5 % on refinement
#: (see benchmarks/bench_sinter.py and tests/sintering/thermal/test_mesh_convergence.py).
MESH_PRESETS = {
    "reference": (30e-6, 30e-6, 50e-6),
    "converged": (30e-6, 30e-6, 10e-6),
}


def graded_axis(fine_lo: float, fine_hi: float, h: float, lo: float, hi: float,
                growth: float = 1.3, h_max: float | None = None) -> np.ndarray:
    """Node coordinates: spacing ~h on [fine_lo, fine_hi], growing by `growth` to [lo, hi]."""
    if not (lo <= fine_lo < fine_hi <= hi):
        raise InputError("mesh extent", (lo, fine_lo, fine_hi, hi), "need lo <= fine_lo < fine_hi <= hi")
    n = max(1, int(np.ceil((fine_hi - fine_lo) / h - 1e-9)))
    core = np.linspace(fine_lo, fine_hi, n + 1)
    hh = (fine_hi - fine_lo) / n
    h_max = h_max if h_max is not None else 40 * hh

    def grow(start, end, sign):
        pts, step, pos = [], hh, start
        while sign * (end - pos) > 1e-12:
            step = min(step * growth, h_max)
            nxt = pos + sign * step
            if sign * (end - nxt) < 0.5 * step:  # merge a sliver into the last cell
                nxt = end
            pts.append(nxt)
            pos = nxt
        return pts

    left = grow(fine_lo, lo, -1.0)[::-1]
    right = grow(fine_hi, hi, +1.0)
    return np.concatenate([left, core, right])


@dataclass(frozen=True)
class Mesh:
    x: np.ndarray   # node coordinates along x (m), increasing
    y: np.ndarray
    z: np.ndarray   # depth below the surface (m), z[0] = 0
    fine_spacing_m: tuple[float, float, float]

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.x), len(self.y), len(self.z))

    @property
    def n_nodes(self) -> int:
        return len(self.x) * len(self.y) * len(self.z)

    @property
    def n_elements(self) -> int:
        return (len(self.x) - 1) * (len(self.y) - 1) * (len(self.z) - 1)

    def points(self) -> np.ndarray:
        """(n_nodes, 3) coordinates in C order (x slowest), z pointing DOWN."""
        X, Y, Z = np.meshgrid(self.x, self.y, self.z, indexing="ij")
        return np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])

    def hexahedra(self) -> np.ndarray:
        """(n_elements, 8) node indices in VTK hexahedron order (for z up)."""
        nx, ny, nz = self.shape
        i, j, k = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), np.arange(nz - 1), indexing="ij")
        i, j, k = i.ravel(), j.ravel(), k.ravel()
        nid = lambda a, b, c: (a * ny + b) * nz + c  # noqa: E731
        # bottom face (deeper, k+1) first so that the cell is positively oriented with z up
        return np.column_stack([nid(i, j, k + 1), nid(i + 1, j, k + 1), nid(i + 1, j + 1, k + 1),
                                nid(i, j + 1, k + 1), nid(i, j, k), nid(i + 1, j, k),
                                nid(i + 1, j + 1, k), nid(i, j + 1, k)])


def _check_nodes(nodes: float, spacing_m, attenuation_per_m: float) -> None:
    dx, dy, dz = spacing_m
    check_bound("mesh_nodes", nodes, "mesh (dx, dy, dz in mm)",
                f"{dx * 1e3:g}, {dy * 1e3:g}, {dz * 1e3:g}",
                f"fine spacing and depth: 4 / attenuation {attenuation_per_m:g} 1/m or 3 layers")


def build_mesh(path_bbox: tuple[float, float, float, float], spacing_m: tuple[float, float, float],
               spot_radius_m: float, layer_thickness_m: float, attenuation_per_m: float,
               margin_m: float = 0.6e-3, depth_m: float | None = None,
               growth: float = 1.3) -> Mesh:
    """Mesh around the scan path's bounding box (x0, x1, y0, y1).

    Fine window: the spot's footprint (1.5 r beyond the path, where the Gaussian
    falls below 1 % of its peak) and a depth covering the melt pool (the larger
    of 3 layers and 4 optical penetration depths).  Coarse cells then reach
    `margin_m` further, where the far faces no longer matter
    (tests/sintering/thermal/test_domain.py shows it).
    """
    dx, dy, dz = (require_positive(f"mesh spacing {a} (m)", s) for a, s in zip("xyz", spacing_m))
    r = require_positive("spot radius (m)", spot_radius_m)
    for a, s in zip("xyz", (dx, dy, dz)):
        if s > r / 4:
            raise InputError(f"mesh spacing d{a} (m)", s,
                             f"must be <= spot radius / 4 = {r / 4:.3g} m so the spot spans >= 8 elements",
                             "the mesh is too coarse for the spot")
    x0, x1, y0, y1 = path_bbox
    pad = 1.5 * r
    fine_depth = max(3.0 * layer_thickness_m, 4.0 / attenuation_per_m)
    depth = depth_m if depth_m is not None else fine_depth + margin_m
    # the fine window alone, before any axis is made: refused beyond the mesh-node bound
    fine = ((x1 - x0 + 2 * pad) / dx + 1) * ((y1 - y0 + 2 * pad) / dy + 1) * (fine_depth / dz + 1)
    _check_nodes(fine, spacing_m, attenuation_per_m)
    x = graded_axis(x0 - pad, x1 + pad, dx, x0 - pad - margin_m, x1 + pad + margin_m, growth)
    y = graded_axis(y0 - pad, y1 + pad, dy, y0 - pad - margin_m, y1 + pad + margin_m, growth)
    z = graded_axis(0.0, fine_depth, dz, 0.0, max(depth, fine_depth), growth)
    _check_nodes(len(x) * len(y) * len(z), spacing_m, attenuation_per_m)
    return Mesh(x=x, y=y, z=z, fine_spacing_m=(dx, dy, dz))
