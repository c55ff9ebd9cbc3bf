"""Quasi-static linear thermo-elasticity on the thermal hex mesh, with element birth.

The model (METHOD 3.1):
* trilinear hexahedra, 2x2x2 Gauss (exact for the box elements of the tensor
  mesh), small strain, isotropic Hooke's law plus the thermal strain
  eps_th = int_{T_ref}^{T} alpha dT on the normal components;
* soft elements: powder and melt carry (almost) no stress.  Their Lame
  constants are `soft_ratio` (default 1e-6) times the solid's and they get no
  thermal strain; they only keep the matrix regular and carry the part;
* element birth: an element becomes stress-bearing when it is consolidated and
  has solidified (the caller's `active` mask, see coupling.py).  It is born
  stress-free at its reference temperature T_ref (its solidification
  temperature): from then on its stress follows the strain increments since
  birth, sigma += D (d eps - d eps_th).  An element that leaves the active set
  (re-melted) releases its stress.  Every step is solved to equilibrium with
  the current stiffness, so the stress after several steps carries the history
  of which material was already solid while the rest was still hot;
* the linear systems K du = r are solved by conjugate gradients preconditioned
  with smoothed-aggregation AMG (pyamg) whose near-null space is the six
  rigid-body modes; Dirichlet dofs keep their diagonal only (symmetric).
Coordinates are the thermal mesh's: x, y in the bed plane, z the depth
(downward); a displacement u_z > 0 moves a point DOWN.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...errors import InputError, require_positive
from ..thermal.mesh import Mesh
from . import kernels
from .elastic import ElasticProperties

BOUNDARIES = ("bottom", "clamped", "free")
_IDENT = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])


def boundary_dofs(mesh: Mesh, boundary: str = "bottom") -> np.ndarray:
    """Fixed-dof mask (3 n_nodes,) of a named support.

    'bottom'  (default): the deepest face slides freely in x, y but cannot move in z;
              one bottom corner is pinned in x, y and a second one in y (no rigid
              in-plane motion or spin).  The part then rests on the bed below it.
    'clamped': the deepest face is fixed in x, y, z (a rigid substrate).
    'free'   : 3-2-1 statically determinate support (three bottom corners): the
              body expands and bends freely.
    """
    if boundary not in BOUNDARIES:
        raise InputError("boundary", boundary, f"must be one of {list(BOUNDARIES)}")
    nx, ny, nz = mesh.shape
    fixed = np.zeros((nx, ny, nz, 3), dtype=bool)
    kb = nz - 1
    if boundary == "clamped":
        fixed[:, :, kb, :] = True
    elif boundary == "bottom":
        fixed[:, :, kb, 2] = True
        fixed[0, 0, kb, 0:2] = True
        fixed[nx - 1, 0, kb, 1] = True
    else:
        fixed[0, 0, kb, :] = True
        fixed[nx - 1, 0, kb, 1:] = True
        fixed[0, ny - 1, kb, 2] = True
    return fixed.reshape(-1)


def rigid_body_modes(points: np.ndarray) -> np.ndarray:
    """(3 n, 6) translations and small rotations about the centroid (AMG near-null space)."""
    p = points - points.mean(axis=0)
    n = len(p)
    B = np.zeros((n, 3, 6))
    for c in range(3):
        B[:, c, c] = 1.0
    # rotation about x: (0, -z, y); about y: (z, 0, -x); about z: (-y, x, 0)
    B[:, 1, 3], B[:, 2, 3] = -p[:, 2], p[:, 1]
    B[:, 0, 4], B[:, 2, 4] = p[:, 2], -p[:, 0]
    B[:, 0, 5], B[:, 1, 5] = -p[:, 1], p[:, 0]
    return B.reshape(3 * n, 6)


@dataclass
class LinearSolveInfo:
    iterations: int
    relative_residual: float
    setup_s: float
    solve_s: float
    assembly_s: float


class ElasticSystem:
    """Assembles and solves K du = r on one mesh with a fixed support.

    The CSR pattern, the rigid-body modes and the support are built once; the
    values are re-assembled whenever the stiffness field changes (element birth).
    """

    def __init__(self, mesh: Mesh, fixed: np.ndarray, *, rtol: float = 1e-8, max_iterations: int = 3000):
        self.mesh = mesh
        self.x = np.ascontiguousarray(mesh.x, dtype=float)
        self.y = np.ascontiguousarray(mesh.y, dtype=float)
        self.z = np.ascontiguousarray(mesh.z, dtype=float)
        nx, ny, nz = mesh.shape
        if min(nx, ny, nz) < 2:
            raise InputError("mesh shape", mesh.shape, "needs at least 2 nodes along every axis")
        self.ndof = 3 * mesh.n_nodes
        fixed = np.asarray(fixed, dtype=bool).reshape(-1)
        if fixed.shape != (self.ndof,):
            raise InputError("fixed dofs", fixed.shape, f"must have 3 * n_nodes = {self.ndof} entries")
        self.fixed = fixed
        self.rtol = require_positive("rtol", rtol)
        self.max_iterations = int(max_iterations)
        indptr = kernels.row_pointer(nx, ny, nz)
        itype = np.int32 if indptr[-1] < 2**31 - 1 else np.int64
        self.indptr = indptr.astype(itype)
        self.indices = np.empty(int(indptr[-1]), dtype=itype)
        self.data = np.empty(int(indptr[-1]))
        self.B = rigid_body_modes(mesh.points())
        self._ml = None
        self.A = None

    def assemble(self, lam: np.ndarray, mu: np.ndarray) -> float:
        t0 = time.perf_counter()
        kernels.assemble(self.x, self.y, self.z, np.ascontiguousarray(lam, dtype=float),
                         np.ascontiguousarray(mu, dtype=float), self.fixed, self.indptr,
                         self.indices, self.data)
        self.A = sp.csr_matrix((self.data, self.indices, self.indptr), shape=(self.ndof, self.ndof))
        self._ml = None
        return time.perf_counter() - t0

    def solve(self, rhs: np.ndarray, assembly_s: float = 0.0) -> tuple[np.ndarray, LinearSolveInfo]:
        b = np.array(rhs, dtype=float)
        b[self.fixed] = 0.0
        bnorm = float(np.linalg.norm(b))
        if bnorm == 0.0:
            return np.zeros(self.ndof), LinearSolveInfo(0, 0.0, 0.0, 0.0, assembly_s)
        t0 = time.perf_counter()
        if self._ml is None:
            self._ml = pyamg.smoothed_aggregation_solver(
                # 'local' weighting of the prolongation smoother avoids an eigenvalue
                # estimate that cost more than the rest of the setup
                self.A.tobsr(blocksize=(3, 3)), B=self.B, improve_candidates=None,
                smooth=("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"}),
                presmoother=("block_gauss_seidel", {"sweep": "forward"}),
                postsmoother=("block_gauss_seidel", {"sweep": "backward"}),
                max_coarse=1000, max_levels=12, coarse_solver="splu")
        t1 = time.perf_counter()
        count = [0]

        def cb(_):
            count[0] += 1

        du, info = spla.cg(self.A, b, rtol=self.rtol, atol=0.0, maxiter=self.max_iterations,
                           M=self._ml.aspreconditioner(cycle="V"), callback=cb)
        t2 = time.perf_counter()
        res = float(np.linalg.norm(b - self.A @ du)) / bnorm
        if info != 0 and res > 10 * self.rtol:
            raise RuntimeError(f"AMG-CG did not converge: relative residual {res:.3g} after "
                               f"{count[0]} iterations (rtol {self.rtol:g})")
        return du, LinearSolveInfo(count[0], res, t1 - t0, t2 - t1, assembly_s)


@dataclass
class MechanicalState:
    """Fields after one step of the history (element values are Gauss-point averages)."""
    label: str
    time_s: float | None
    displacement_m: np.ndarray      # (n_nodes, 3), mesh axes (z = depth, down)
    stress_Pa: np.ndarray           # (n_el, 6) Voigt xx yy zz xy yz xz
    strain: np.ndarray              # (n_el, 6) total strain since birth (tensor shear)
    thermal_strain: np.ndarray      # (n_el, 6) thermal strain since birth
    von_mises_Pa: np.ndarray        # (n_el,)
    active: np.ndarray              # (n_el,) bool: stress-bearing
    distortion_m: np.ndarray        # (n_nodes, 3) displacement since the node's birth minus the part's
                                    # best-fit rigid motion and uniform dilatation (shape change)
    temperature_C: np.ndarray       # (n_nodes,)
    solve: LinearSolveInfo
    equilibrium_residual: float     # |F_int(sigma)| / |load of the step| after the solve


def von_mises(s: np.ndarray) -> np.ndarray:
    sxx, syy, szz, sxy, syz, sxz = (s[..., i] for i in range(6))
    return np.sqrt(0.5 * ((sxx - syy) ** 2 + (syy - szz) ** 2 + (szz - sxx) ** 2)
                   + 3.0 * (sxy ** 2 + syz ** 2 + sxz ** 2))


def _similarity_fit(points: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Least-squares rigid motion + uniform dilatation t + w x p + s p (p about the centroid).

    Removing it from the displacements leaves the shape distortion: a free uniform
    thermal shrink or a drift of the part in the soft bed is not distortion.
    """
    if len(points) < 4:
        return np.broadcast_to(u.mean(axis=0), u.shape).copy()
    p = points - points.mean(axis=0)
    n = len(p)
    Bm = np.zeros((n, 3, 7))
    for k in range(3):
        Bm[:, k, k] = 1.0
        Bm[:, k, 6] = p[:, k]
    Bm[:, 1, 3], Bm[:, 2, 3] = -p[:, 2], p[:, 1]
    Bm[:, 0, 4], Bm[:, 2, 4] = p[:, 2], -p[:, 0]
    Bm[:, 0, 5], Bm[:, 1, 5] = -p[:, 1], p[:, 0]
    M = Bm.reshape(3 * n, 7)
    coef, *_ = np.linalg.lstsq(M, u.reshape(-1), rcond=None)
    return (M @ coef).reshape(n, 3)


def _element_nodes(mesh: Mesh) -> np.ndarray:
    """(n_el, 8) node ids of every element in the kernels' local order 4a + 2b + c."""
    nx, ny, nz = mesh.shape
    i, j, k = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), np.arange(nz - 1), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    cols = [((i + a) * ny + j + b) * nz + k + c for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    return np.column_stack(cols)


def crop_box(mesh: Mesh, active: np.ndarray, margin: int) -> tuple[tuple[slice, slice, slice], Mesh]:
    """Node slices and sub-mesh of the box around the active elements plus `margin` element layers.

    Why: stress-bearing material is a thin track in a large soft bed; the soft
    elements beyond a few layers carry ~soft_ratio of the load, so cutting them
    off changes the stresses by O(soft_ratio) and makes the solve several times
    cheaper.  The top face (depth 0) is kept; it is free anyway.
    """
    ne_shape = tuple(n - 1 for n in mesh.shape)
    a = np.asarray(active, dtype=bool).reshape(ne_shape)
    if not a.any():
        return (slice(0, mesh.shape[0]), slice(0, mesh.shape[1]), slice(0, mesh.shape[2])), mesh
    idx = np.nonzero(a)
    sl = tuple(slice(max(0, int(i.min()) - margin), min(n - 1, int(i.max()) + 1 + margin) + 1)
               for i, n in zip(idx, mesh.shape))
    sub = Mesh(x=mesh.x[sl[0]], y=mesh.y[sl[1]], z=mesh.z[sl[2]], fine_spacing_m=mesh.fine_spacing_m)
    return sl, sub


def check_nodal_field(mesh: Mesh, T, what: str = "temperature field") -> np.ndarray:
    """Nodal field of shape mesh.shape or (n_nodes,) -> flat float array, else InputError."""
    a = np.asarray(T, dtype=float)
    if a.shape not in (mesh.shape, (mesh.n_nodes,)):
        raise InputError(f"{what} shape", a.shape,
                         f"must match the mesh: {mesh.shape} nodes (or ({mesh.n_nodes},))")
    if not np.all(np.isfinite(a)):
        raise InputError(what, "non-finite values", "must be finite everywhere")
    return np.ascontiguousarray(a.reshape(-1))


def solve_history(mesh: Mesh, props: ElasticProperties, temperatures, active, reference_C, *,
                  boundary: str | np.ndarray = "bottom", soft_ratio: float = 1e-6,
                  labels=None, times_s=None, rtol: float = 1e-8, max_iterations: int = 3000,
                  progress=None) -> list[MechanicalState]:
    """Quasi-static stress history of a sequence of temperature fields.

    temperatures: list of nodal fields (mesh.shape or flat), °C.
    active: list (same length) of element masks (n_el,) or element-grid arrays: which
        elements bear stress at that step (consolidated and solidified).
    reference_C: stress-free temperature of an element when it is born: scalar or (n_el,).
    boundary: a name of `BOUNDARIES` or an explicit fixed-dof mask (3 n_nodes,).
    A single step with all elements active is the classic total formulation
    sigma = D (eps - eps_th(T) + eps_th(T_ref)).
    """
    temps = list(temperatures)
    acts = list(active)
    if not temps:
        raise InputError("temperatures", "[]", "need at least one temperature field")
    if len(acts) != len(temps):
        raise InputError("active masks", len(acts), f"need one per temperature field ({len(temps)})")
    soft = float(soft_ratio)
    if not (0.0 < soft <= 1.0):
        raise InputError("soft_ratio", soft_ratio, "must lie in (0, 1]")
    ne, nn = mesh.n_elements, mesh.n_nodes
    Tflat = [check_nodal_field(mesh, T, f"temperature field {i}") for i, T in enumerate(temps)]
    masks = []
    for i, a in enumerate(acts):
        m = np.asarray(a)
        if m.size != ne:
            raise InputError(f"active mask {i} size", m.size, f"must be the number of elements {ne}")
        masks.append(m.reshape(-1).astype(bool))
    Tref = np.asarray(reference_C, dtype=float).reshape(-1)
    if Tref.size == 1:
        Tref = np.full(ne, Tref[0])
    elif Tref.size != ne:
        raise InputError("reference_C size", Tref.size, f"must be a scalar or one per element ({ne})")
    if isinstance(boundary, str):
        fixed = boundary_dofs(mesh, boundary)
    else:
        fixed = np.asarray(boundary, dtype=bool).reshape(-1)
    labels = list(labels) if labels is not None else [f"step {i}" for i in range(len(temps))]
    times = list(times_s) if times_s is not None else [None] * len(temps)

    system = ElasticSystem(mesh, fixed, rtol=rtol, max_iterations=max_iterations)
    nx, ny, nz = mesh.shape
    lam_s, mu_s = props.lame
    A_ref = props.expansion_integral(Tref)                 # (n_el,)
    conn = _element_nodes(mesh)
    pts = mesh.points()

    sig = np.zeros((ne, 8, 6))
    eps = np.zeros((ne, 8, 6))
    eth = np.zeros((ne, 8, 6))
    A_last = np.zeros((ne, 8))
    prev = np.zeros(ne, dtype=bool)
    u = np.zeros(3 * nn)
    node_born = np.zeros(nn, dtype=bool)
    u_birth = np.zeros((nn, 3))
    Tgp = np.empty((ne, 8))
    deps = np.empty((ne, 8, 6))
    fint = np.empty(3 * nn)
    lam = np.empty(ne)
    mu = np.empty(ne)
    states = []
    last_mask = None
    for step, (T, act) in enumerate(zip(Tflat, masks)):
        born = act & ~prev
        died = prev & ~act
        sig[born | died] = 0.0
        eps[born] = 0.0
        eth[born | died] = 0.0
        kernels.gauss_temperature(T, nx, ny, nz, Tgp)
        A_gp = props.expansion_integral(Tgp)
        start = np.where(born[:, None], A_ref[:, None], A_last)
        dth = np.where(act[:, None], A_gp - start, 0.0)
        lam[:] = np.where(act, lam_s, soft * lam_s)
        mu[:] = np.where(act, mu_s, soft * mu_s)
        K3 = (3.0 * lam + 2.0 * mu)[:, None, None]
        sig -= K3 * dth[:, :, None] * _IDENT
        eth += dth[:, :, None] * _IDENT
        kernels.internal_force(system.x, system.y, system.z, sig, fint)
        rhs = -fint
        ta = 0.0
        if last_mask is None or not np.array_equal(last_mask, act):
            ta = system.assemble(lam, mu)
            last_mask = act.copy()
        du, info = system.solve(rhs, assembly_s=ta)
        kernels.gauss_strain(system.x, system.y, system.z, du, deps)
        tr = deps[:, :, 0] + deps[:, :, 1] + deps[:, :, 2]
        sig += lam[:, None, None] * tr[:, :, None] * _IDENT + 2.0 * mu[:, None, None] * deps
        eps += deps
        u += du
        A_last = np.where(act[:, None], A_gp, A_last)
        # equilibrium check of the updated stress (independent of the CG residual)
        kernels.internal_force(system.x, system.y, system.z, sig, fint)
        fint[fixed] = 0.0
        bn = float(np.linalg.norm(rhs[~fixed]))
        eq = float(np.linalg.norm(fint)) / bn if bn > 0 else 0.0
        # nodes of active elements: displacement since they first belonged to the part
        # (a node born in this step starts from the displacement before the step)
        on = np.zeros(nn, dtype=bool)
        on[conn[act].ravel()] = True
        U = u.reshape(nn, 3)
        new_nodes = on & ~node_born
        u_birth[new_nodes] = U[new_nodes] - du.reshape(nn, 3)[new_nodes]
        node_born |= on
        dist = np.zeros((nn, 3))
        if on.any():
            rel = U[on] - u_birth[on]
            dist[on] = rel - _similarity_fit(pts[on], rel)
        s_el = sig.mean(axis=1)
        states.append(MechanicalState(
            label=str(labels[step]), time_s=times[step], displacement_m=U.copy(), stress_Pa=s_el,
            strain=eps.mean(axis=1), thermal_strain=eth.mean(axis=1), von_mises_Pa=von_mises(s_el),
            active=act.copy(), distortion_m=dist, temperature_C=T.copy(), solve=info,
            equilibrium_residual=eq))
        prev = act
        if progress is not None:
            progress(step + 1, len(Tflat))
    return states


def summary(mesh: Mesh, state: MechanicalState, props: ElasticProperties) -> dict:
    """Max von Mises (and where), ratio to yield, max displacement and distortion of the part."""
    nx, ny, nz = mesh.shape
    out = {"label": state.label, "time_s": state.time_s, "stress_bearing_elements": int(state.active.sum()),
           "cg_iterations": state.solve.iterations, "relative_residual": state.solve.relative_residual,
           "equilibrium_residual": state.equilibrium_residual,
           "solve_s": state.solve.setup_s + state.solve.solve_s + state.solve.assembly_s}
    if not state.active.any():
        out.update({"max_von_mises_MPa": 0.0, "yield_ratio": 0.0, "max_von_mises_at_mm": None,
                    "max_displacement_um": 0.0, "max_distortion_um": 0.0})
        return out
    vm = np.where(state.active, state.von_mises_Pa, -1.0)
    e = int(np.argmax(vm))
    ei, ej, ek = np.unravel_index(e, (nx - 1, ny - 1, nz - 1))
    centre = [float(0.5 * (mesh.x[ei] + mesh.x[ei + 1])), float(0.5 * (mesh.y[ej] + mesh.y[ej + 1])),
              float(0.5 * (mesh.z[ek] + mesh.z[ek + 1]))]
    d = np.linalg.norm(state.distortion_m, axis=1)
    nd = int(np.argmax(d))
    conn = _element_nodes(mesh)
    on = np.zeros(mesh.n_nodes, dtype=bool)
    on[conn[state.active].ravel()] = True
    umax = float(np.linalg.norm(state.displacement_m[on], axis=1).max())
    out.update({"max_von_mises_MPa": float(vm[e]) * 1e-6, "yield_ratio": float(vm[e]) / props.yield_stress_Pa,
                "max_von_mises_at_mm": {"x": centre[0] * 1e3, "y": centre[1] * 1e3, "depth": centre[2] * 1e3},
                "max_displacement_um": umax * 1e6, "max_distortion_um": float(d[nd]) * 1e6,
                "max_distortion_at_mm": dict(zip(("x", "y", "depth"), (mesh.points()[nd] * 1e3).tolist()))})
    return out
