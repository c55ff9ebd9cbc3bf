"""Compiled kernels of the trilinear hexahedral elasticity on the tensor-product mesh.

Why this layout: the thermal mesh is a tensor product of three graded axes, so
every element is an axis-aligned box and its stiffness factorises into 1D
integrals (exact with 2x2x2 Gauss).  The global matrix is built straight into
its CSR arrays by a gather over nodes (each thread owns whole rows: no data
races, no (n_el, 24, 24) element-matrix array, memory linear in the mesh).

Conventions: node id n = (i * ny + j) * nz + k (C order, x slowest), dof 3n + c;
element id e = (i * (ny-1) + j) * (nz-1) + k with nodes i..i+1, j..j+1, k..k+1;
local node (a, b, c) in {0, 1}^3, local index 4a + 2b + c; Gauss point
(ga, gb, gc) in {0, 1}^3 at local coordinate (1 -+ 1/sqrt 3) / 2, index
4ga + 2gb + gc.  Tensors in Voigt order xx, yy, zz, xy, yz, xz (tensor, not
engineering, shear strains).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

GP = np.array([0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)])


def row_pointer(nx: int, ny: int, nz: int) -> np.ndarray:
    """CSR indptr: every dof of node n couples to the 3 dofs of its <= 27 neighbours."""
    def c(n):
        v = np.full(n, 3, dtype=np.int64)
        v[0] -= 1
        v[-1] -= 1
        if n == 1:
            v[:] = 1
        return v
    nb = (c(nx)[:, None, None] * c(ny)[None, :, None] * c(nz)[None, None, :]).ravel()
    rowlen = np.repeat(3 * nb, 3)
    indptr = np.zeros(3 * nx * ny * nz + 1, dtype=np.int64)
    np.cumsum(rowlen, out=indptr[1:])
    return indptr


@njit(cache=True, inline="always")
def _f1d(d, p, q, aI, aJ, h):
    """1D factor of G^{pq}_{IJ} = int d_p N_I d_q N_J dV along direction d."""
    sI = 1.0 if aI == 1 else -1.0
    sJ = 1.0 if aJ == 1 else -1.0
    if d == p and d == q:
        return sI * sJ / h
    if d == p:
        return 0.5 * sI
    if d == q:
        return 0.5 * sJ
    return h / 3.0 if aI == aJ else h / 6.0


@njit(cache=True, parallel=True)
def assemble(x, y, z, lam, mu, fixed, indptr, indices, data):
    """Fill CSR (indices, data) of the stiffness; rows/cols of fixed dofs become identity-like.

    lam, mu: Lame constants per element (flat, element order).  fixed: bool per dof;
    a fixed dof keeps its diagonal (a stiffness-sized number for a well-scaled AMG)
    and loses every other entry of its row and column, so the matrix stays symmetric.
    """
    nx, ny, nz = len(x), len(y), len(z)
    nn = nx * ny * nz
    for n in prange(nn):
        i = n // (ny * nz)
        j = (n // nz) % ny
        k = n % nz
        ilo = -1 if i > 0 else 0
        jlo = -1 if j > 0 else 0
        klo = -1 if k > 0 else 0
        cx = (1 if i < nx - 1 else 0) - ilo + 1
        cy = (1 if j < ny - 1 else 0) - jlo + 1
        cz = (1 if k < nz - 1 else 0) - klo + 1
        # column indices (neighbours in increasing node order)
        for p in range(3):
            r0 = indptr[3 * n + p]
            pos = 0
            for di in range(ilo, ilo + cx):
                for dj in range(jlo, jlo + cy):
                    for dk in range(klo, klo + cz):
                        m = ((i + di) * ny + (j + dj)) * nz + (k + dk)
                        for q in range(3):
                            indices[r0 + 3 * pos + q] = 3 * m + q
                            data[r0 + 3 * pos + q] = 0.0
                        pos += 1
        G = np.empty((3, 3))
        for ei in range(i - 1, i + 1):
            if ei < 0 or ei >= nx - 1:
                continue
            for ej in range(j - 1, j + 1):
                if ej < 0 or ej >= ny - 1:
                    continue
                for ek in range(k - 1, k + 1):
                    if ek < 0 or ek >= nz - 1:
                        continue
                    e = (ei * (ny - 1) + ej) * (nz - 1) + ek
                    hx, hy, hz = x[ei + 1] - x[ei], y[ej + 1] - y[ej], z[ek + 1] - z[ek]
                    la, m_ = lam[e], mu[e]
                    aI, bI, cI = i - ei, j - ej, k - ek
                    for aJ in range(2):
                        for bJ in range(2):
                            for cJ in range(2):
                                for p in range(3):
                                    for q in range(3):
                                        G[p, q] = (_f1d(0, p, q, aI, aJ, hx) * _f1d(1, p, q, bI, bJ, hy)
                                                   * _f1d(2, p, q, cI, cJ, hz))
                                tr = G[0, 0] + G[1, 1] + G[2, 2]
                                pos = ((ei + aJ - i - ilo) * cy + (ej + bJ - j - jlo)) * cz + (ek + cJ - k - klo)
                                for p in range(3):
                                    r0 = indptr[3 * n + p] + 3 * pos
                                    for q in range(3):
                                        v = la * G[p, q] + m_ * G[q, p]
                                        if p == q:
                                            v += m_ * tr
                                        data[r0 + q] += v
        # Dirichlet: zero the row and column of fixed dofs, keep their diagonal
        for p in range(3):
            r = 3 * n + p
            for t in range(indptr[r], indptr[r + 1]):
                c = indices[t]
                if (fixed[r] or fixed[c]) and c != r:
                    data[t] = 0.0


@njit(cache=True, parallel=True)
def gauss_temperature(T, nx, ny, nz, out):
    """Trilinear interpolation of nodal T (flat) at the 8 Gauss points of every element."""
    g0, g1 = GP[0], GP[1]
    ne = (nx - 1) * (ny - 1) * (nz - 1)
    for e in prange(ne):
        ei = e // ((ny - 1) * (nz - 1))
        ej = (e // (nz - 1)) % (ny - 1)
        ek = e % (nz - 1)
        for g in range(8):
            ga, gb, gc = g // 4, (g // 2) % 2, g % 2
            xi = g0 if ga == 0 else g1
            et = g0 if gb == 0 else g1
            ze = g0 if gc == 0 else g1
            s = 0.0
            for a in range(2):
                wa = xi if a == 1 else 1.0 - xi
                for b in range(2):
                    wb = et if b == 1 else 1.0 - et
                    for c in range(2):
                        wc = ze if c == 1 else 1.0 - ze
                        s += wa * wb * wc * T[((ei + a) * ny + ej + b) * nz + ek + c]
            out[e, g] = s


@njit(cache=True, parallel=True)
def gauss_strain(x, y, z, u, out):
    """Small strain sym(grad u) at the Gauss points: out (n_el, 8, 6), Voigt xx yy zz xy yz xz."""
    nx, ny, nz = len(x), len(y), len(z)
    ne = (nx - 1) * (ny - 1) * (nz - 1)
    for e in prange(ne):
        ei = e // ((ny - 1) * (nz - 1))
        ej = (e // (nz - 1)) % (ny - 1)
        ek = e % (nz - 1)
        h = (x[ei + 1] - x[ei], y[ej + 1] - y[ej], z[ek + 1] - z[ek])
        F = np.zeros((3, 3))
        for g in range(8):
            ga, gb, gc = g // 4, (g // 2) % 2, g % 2
            xi = GP[ga]
            et = GP[gb]
            ze = GP[gc]
            F[:, :] = 0.0
            for a in range(2):
                La = xi if a == 1 else 1.0 - xi
                sa = 1.0 if a == 1 else -1.0
                for b in range(2):
                    Lb = et if b == 1 else 1.0 - et
                    sb = 1.0 if b == 1 else -1.0
                    for c in range(2):
                        Lc = ze if c == 1 else 1.0 - ze
                        sc = 1.0 if c == 1 else -1.0
                        nd = ((ei + a) * ny + ej + b) * nz + ek + c
                        dN0 = sa / h[0] * Lb * Lc
                        dN1 = La * sb / h[1] * Lc
                        dN2 = La * Lb * sc / h[2]
                        for comp in range(3):
                            uc = u[3 * nd + comp]
                            F[comp, 0] += uc * dN0
                            F[comp, 1] += uc * dN1
                            F[comp, 2] += uc * dN2
            out[e, g, 0] = F[0, 0]
            out[e, g, 1] = F[1, 1]
            out[e, g, 2] = F[2, 2]
            out[e, g, 3] = 0.5 * (F[0, 1] + F[1, 0])
            out[e, g, 4] = 0.5 * (F[1, 2] + F[2, 1])
            out[e, g, 5] = 0.5 * (F[0, 2] + F[2, 0])


@njit(cache=True, parallel=True)
def internal_force(x, y, z, sig, out):
    """Nodal forces f_{n,p} = sum_e int sigma_pd d_d N_n dV (Gauss), gathered per node (race-free)."""
    nx, ny, nz = len(x), len(y), len(z)
    nn = nx * ny * nz
    for n in prange(nn):
        i = n // (ny * nz)
        j = (n // nz) % ny
        k = n % nz
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        for ei in range(i - 1, i + 1):
            if ei < 0 or ei >= nx - 1:
                continue
            for ej in range(j - 1, j + 1):
                if ej < 0 or ej >= ny - 1:
                    continue
                for ek in range(k - 1, k + 1):
                    if ek < 0 or ek >= nz - 1:
                        continue
                    e = (ei * (ny - 1) + ej) * (nz - 1) + ek
                    hx, hy, hz = x[ei + 1] - x[ei], y[ej + 1] - y[ej], z[ek + 1] - z[ek]
                    w = hx * hy * hz / 8.0
                    a, b, c = i - ei, j - ej, k - ek
                    sa = 1.0 if a == 1 else -1.0
                    sb = 1.0 if b == 1 else -1.0
                    sc = 1.0 if c == 1 else -1.0
                    for g in range(8):
                        ga, gb, gc = g // 4, (g // 2) % 2, g % 2
                        xi, et, ze = GP[ga], GP[gb], GP[gc]
                        La = xi if a == 1 else 1.0 - xi
                        Lb = et if b == 1 else 1.0 - et
                        Lc = ze if c == 1 else 1.0 - ze
                        d0 = sa / hx * Lb * Lc
                        d1 = La * sb / hy * Lc
                        d2 = La * Lb * sc / hz
                        s = sig[e, g]
                        f0 += w * (s[0] * d0 + s[3] * d1 + s[5] * d2)
                        f1 += w * (s[3] * d0 + s[1] * d1 + s[4] * d2)
                        f2 += w * (s[5] * d0 + s[4] * d1 + s[2] * d2)
        out[3 * n] = f0
        out[3 * n + 1] = f1
        out[3 * n + 2] = f2
