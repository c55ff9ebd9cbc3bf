"""A straightforward scikit-fem solver of one laser track: the benchmark's baseline.

What a careful engineer would write first with a general FEM library, to set
pbfwindow's specialised solver against:

* `MeshHex.init_tensor` on the SAME node coordinates as pbfwindow's mesh (the
  depth axis flipped into an upward z: skfem z = -depth), trilinear ElementHex1;
* constant properties (the powder: k = k_s (1 - porosity), rho_powder c_p),
  assembled stiffness K and consistent mass M, top-face convection R with a
  constant coefficient (radiation linearised about the ambient may be folded in);
* implicit Euler on theta = T - T_preheat (ambient = preheat, so R needs no load):
      (M/dt + K + R) theta^{n+1} = M/dt theta^n + f^{n+1/2},
  f the Gaussian + Beer-Lambert source assembled as a LinearForm with the spot
  at the step's midpoint, solved by scipy CG with a Jacobi preconditioner,
  warm-started from the previous step;
* the time step such that the spot moves at most `max_shift_elements` (default
  half) of the fine element length per step.

The nodal peak temperature rise is tracked over the steps and returned in
pbfwindow's (i, j, k) node order so both solvers can be compared node by node.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from skfem import Basis, BilinearForm, ElementHex1, FacetBasis, LinearForm, MeshHex
from skfem.helpers import dot, grad


@dataclass
class BaselineResult:
    peak_rise_K: np.ndarray     # (nx, ny, nz) peak of T - T_preheat, pbfwindow node order
    final_rise_K: np.ndarray    # (nx, ny, nz) T - T_preheat at the end
    steps: int
    dt_s: float
    cg_iterations: int          # summed over the steps
    delivered_J: float          # sum of the assembled source loads times dt
    setup_s: float              # mesh, bases and matrix assembly
    stepping_s: float           # source assembly + CG solves
    wall_s: float


def node_permutation(skmesh: MeshHex, x, y, z) -> np.ndarray:
    """perm with theta_pbf.ravel() == theta_sk[perm] (pbfwindow C order, x slowest, z = depth)."""
    p = skmesh.p
    i = np.searchsorted(x, p[0] - 1e-12 * (1 + abs(x).max()))
    j = np.searchsorted(y, p[1] - 1e-12 * (1 + abs(y).max()))
    k = np.searchsorted(z, -p[2] - 1e-12 * (1 + z.max()))
    nx, ny, nz = len(x), len(y), len(z)
    if not (np.allclose(x[i], p[0]) and np.allclose(y[j], p[1]) and np.allclose(z[k], -p[2])):
        raise RuntimeError("skfem node coordinates do not match the pbfwindow mesh")
    flat = (i * ny + j) * nz + k
    perm = np.empty(nx * ny * nz, dtype=np.int64)
    perm[flat] = np.arange(len(flat))
    return perm


def solve_track(x, y, z, *, power_W: float, speed_m_s: float, track_length_m: float,
                spot_radius_m: float, attenuation_per_m: float, absorptivity: float,
                conductivity_W_mK: float, volumetric_heat_J_m3K: float,
                surface_coeff_W_m2K: float, end_time_s: float | None = None,
                max_shift_elements: float = 0.5, intorder: int = 2,
                cg_rtol: float = 1e-8) -> BaselineResult:
    """Single pass along +x from x = 0 at y = 0 on the tensor mesh (x, y, depth z)."""
    t0 = time.perf_counter()
    x, y, z = (np.asarray(a, dtype=float) for a in (x, y, z))
    mesh = MeshHex.init_tensor(x, y, -z[::-1])
    elem = ElementHex1()
    basis = Basis(mesh, elem, intorder=intorder)
    top = mesh.facets_satisfying(lambda p: np.abs(p[2]) < 1e-12)
    fbasis = FacetBasis(mesh, elem, facets=top, intorder=intorder)
    k_c, c_v, h_s = conductivity_W_mK, volumetric_heat_J_m3K, surface_coeff_W_m2K

    @BilinearForm
    def stiffness(u, v, w):
        return k_c * dot(grad(u), grad(v))

    @BilinearForm
    def mass(u, v, w):
        return c_v * u * v

    @BilinearForm
    def robin(u, v, w):
        return h_s * u * v

    K = stiffness.assemble(basis)
    M = mass.assemble(basis)
    R = robin.assemble(fbasis)

    t_scan = track_length_m / speed_m_s
    t_end = t_scan if end_time_s is None else float(end_time_s)
    dx_fine = float(np.diff(x).min())
    n_steps = int(np.ceil(t_end * speed_m_s / (max_shift_elements * dx_fine) - 1e-9))
    dt = t_end / n_steps
    A = (M / dt + K + R).tocsr()
    Mdt = (M / dt).tocsr()
    dinv = 1.0 / A.diagonal()
    jacobi = spla.LinearOperator(A.shape, matvec=lambda r: dinv * r, dtype=float)

    r2 = spot_radius_m ** 2
    q0 = absorptivity * attenuation_per_m * 2.0 * power_W / (np.pi * r2)
    beta = attenuation_per_m
    spot = {"x": 0.0}

    @LinearForm
    def laser(v, w):
        depth = -w.x[2]
        rho2 = (w.x[0] - spot["x"]) ** 2 + w.x[1] ** 2
        return q0 * np.exp(-2.0 * rho2 / r2 - beta * depth) * v

    setup_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    theta = np.zeros(mesh.nvertices)
    peak = np.zeros_like(theta)
    iters = [0]

    def count(_):
        iters[0] += 1

    delivered = 0.0
    for n in range(n_steps):
        tm = (n + 0.5) * dt
        if tm < t_scan:
            spot["x"] = speed_m_s * tm
            f = laser.assemble(basis)
            delivered += float(f.sum()) * dt
            b = Mdt @ theta + f
        else:
            b = Mdt @ theta
        theta, info = spla.cg(A, b, x0=theta, rtol=cg_rtol, M=jacobi, callback=count)
        if info != 0:
            raise RuntimeError(f"CG did not converge at step {n} (info={info})")
        np.maximum(peak, theta, out=peak)
    stepping_s = time.perf_counter() - t1

    perm = node_permutation(mesh, x, y, z)
    shape = (len(x), len(y), len(z))
    return BaselineResult(peak_rise_K=peak[perm].reshape(shape), final_rise_K=theta[perm].reshape(shape),
                          steps=n_steps, dt_s=dt, cg_iterations=iters[0], delivered_J=delivered,
                          setup_s=setup_s, stepping_s=stepping_s, wall_s=time.perf_counter() - t0)
