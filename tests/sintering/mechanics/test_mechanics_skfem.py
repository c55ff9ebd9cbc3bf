"""Independent implementation: scikit-fem on the same graded mesh, soft and solid elements, graded T."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from pbfwindow.sintering.mechanics import boundary_dofs, solve_history
from pbfwindow.sintering.thermal.mesh import Mesh

skfem = pytest.importorskip("skfem")


def test_displacements_match_scikit_fem(const_props):
    from skfem import (
        Basis,
        BilinearForm,
        ElementDG,
        ElementHex0,
        ElementHex1,
        ElementVector,
        LinearForm,
        MeshHex,
    )
    from skfem.helpers import ddot, div, eye, sym_grad

    x = 1e-3 * np.array([0.0, 0.05, 0.12, 0.2, 0.3, 0.45, 0.6])
    y = 1e-3 * np.array([0.0, 0.04, 0.1, 0.18, 0.3])
    z = 1e-3 * np.array([0.0, 0.03, 0.07, 0.15])
    m = Mesh(x=x, y=y, z=z, fine_spacing_m=(5e-5, 4e-5, 3e-5))
    P = m.points()
    T = 300.0 + 60.0 * np.exp(-((P[:, 0] - 3e-4) ** 2 + P[:, 1] ** 2) / (2e-4) ** 2) - 100.0 * P[:, 2] / 1.5e-4
    ex, ey, ez = np.meshgrid(0.5 * (x[1:] + x[:-1]), 0.5 * (y[1:] + y[:-1]), 0.5 * (z[1:] + z[:-1]), indexing="ij")
    active = ((ez < 1e-4) & (ex > 0.1e-3) & (ey < 0.2e-3)).ravel()
    soft = 1e-3
    st = solve_history(m, const_props, [T], [active], 351.0, boundary="bottom", soft_ratio=soft, rtol=1e-12)[0]

    # --- scikit-fem, written independently from the weak form
    sk = MeshHex.init_tensor(x, y, z)
    ib = Basis(sk, ElementVector(ElementHex1()))
    tb = ib.with_element(ElementHex1())
    db = ib.with_element(ElementDG(ElementHex0()))
    # map pbfwindow nodes / elements to skfem's
    p = sk.p
    ii = np.searchsorted(x, p[0] - 1e-15)
    jj = np.searchsorted(y, p[1] - 1e-15)
    kk = np.searchsorted(z, p[2] - 1e-15)
    flat = (ii * len(y) + jj) * len(z) + kk
    c = sk.p[:, sk.t].mean(axis=1)
    ei = np.searchsorted(x, c[0]) - 1
    ej = np.searchsorted(y, c[1]) - 1
    ek = np.searchsorted(z, c[2]) - 1
    eflat = (ei * (len(y) - 1) + ej) * (len(z) - 1) + ek
    lam0, mu0 = const_props.lame
    scale = np.where(active[eflat], 1.0, soft)
    lam_f = db.interpolate(lam0 * scale)
    mu_f = db.interpolate(mu0 * scale)
    on_f = db.interpolate(active[eflat].astype(float))
    T_sk = T[flat]
    ALPHA = float(const_props.alpha_per_K[0])

    @BilinearForm
    def a(u, v, w):
        e = sym_grad(u)
        return ddot(w.lam * eye(div(u), 3) + 2.0 * w.mu * e, sym_grad(v))

    @LinearForm
    def f(v, w):
        eth = w.on * ALPHA * (w.T - 351.0)
        return (3.0 * w.lam + 2.0 * w.mu) * eth * div(v)

    K = a.assemble(ib, lam=lam_f, mu=mu_f)
    b = f.assemble(ib, lam=lam_f, mu=mu_f, on=on_f, T=tb.interpolate(T_sk))
    # same support: pbfwindow's dof mask, permuted to skfem's nodal dof order (x,y,z per node)
    fixed_pbf = boundary_dofs(m, "bottom").reshape(-1, 3)
    fixed_sk = fixed_pbf[flat]                     # (n_sk_nodes, 3)
    dofs = ib.nodal_dofs.T                         # (n_sk_nodes, 3)
    D = dofs[fixed_sk]
    from skfem import condense, solve
    u = solve(*condense(K, b, D=D), solver=lambda A, r: spla.spsolve(A.tocsc(), r))
    u_sk = u[dofs]                                 # (n_sk_nodes, 3)
    u_pbf = st.displacement_m[flat]
    assert np.abs(u_pbf).max() > 1e-8
    np.testing.assert_allclose(u_pbf, u_sk, atol=1e-6 * np.abs(u_sk).max())
