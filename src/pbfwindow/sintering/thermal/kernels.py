"""Compiled kernels of the explicit enthalpy scheme (numba, parallel, cached).

The mesh is a tensor product of box elements, so the trilinear element
stiffness factorises: K_e = k_e (Kx*My*Mz + Mx*Ky*Mz + Mx*My*Kz) with the 1D
linear-element matrices K1 = [[1, -1], [-1, 1]] / h and M1 = [[2, 1], [1, 2]] h / 6.
Applying the 1D factors one axis at a time costs ~120 flops per element
instead of 8 x 8 x 3 products.  The element pass writes K_e T_e (8 values per
element); the node pass gathers its 8 neighbours, so no two threads write the
same memory (no data races, no atomics).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

SIGMA_SB = 5.670374419e-8
KELVIN = 273.15


@njit(inline="always")
def _az(d, o, t):
    return (d * t[0] + o * t[1], o * t[0] + d * t[1], d * t[2] + o * t[3], o * t[2] + d * t[3],
            d * t[4] + o * t[5], o * t[4] + d * t[5], d * t[6] + o * t[7], o * t[6] + d * t[7])


@njit(inline="always")
def _ay(d, o, t):
    return (d * t[0] + o * t[2], d * t[1] + o * t[3], o * t[0] + d * t[2], o * t[1] + d * t[3],
            d * t[4] + o * t[6], d * t[5] + o * t[7], o * t[4] + d * t[6], o * t[5] + d * t[7])


@njit(inline="always")
def _ax(d, o, t):
    return (d * t[0] + o * t[4], d * t[1] + o * t[5], d * t[2] + o * t[6], d * t[3] + o * t[7],
            o * t[0] + d * t[4], o * t[1] + d * t[5], o * t[2] + d * t[6], o * t[3] + d * t[7])


@njit(inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3],
            a[4] + b[4], a[5] + b[5], a[6] + b[6], a[7] + b[7])


@njit(inline="always")
def _grid_interp(v, g0, dg, table):
    s = (v - g0) / dg
    if s <= 0.0:
        return table[0]
    n = table.shape[0]
    if s >= n - 1:
        return table[n - 1]
    i = int(s)
    f = s - i
    return table[i] * (1.0 - f) + table[i + 1] * f


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def element_pass(T, phi, x, y, z, Tg0, dTg, ksolid, sfield, kdfield, out):
    """out[i, j, k, a] = (K_e T_e)[a] for every element; local node a = ax*4 + ay*2 + az.

    k_e = k_s(T) ((1 - phi) s_e + phi kd_e) with the element's solid fraction s_e and
    dense factor kd_e (thermal/bed.py); s_e = 1 - porosity, kd_e = 1 is the homogeneous bed.
    """
    nx, ny, nz = T.shape
    for i in prange(nx - 1):
        hx = x[i + 1] - x[i]
        kxd, kxo, mxd, mxo = 1.0 / hx, -1.0 / hx, hx / 3.0, hx / 6.0
        for j in range(ny - 1):
            hy = y[j + 1] - y[j]
            kyd, kyo, myd, myo = 1.0 / hy, -1.0 / hy, hy / 3.0, hy / 6.0
            for k in range(nz - 1):
                t = (T[i, j, k], T[i, j, k + 1], T[i, j + 1, k], T[i, j + 1, k + 1],
                     T[i + 1, j, k], T[i + 1, j, k + 1], T[i + 1, j + 1, k], T[i + 1, j + 1, k + 1])
                t0 = t[0]
                if (t[1] == t0 and t[2] == t0 and t[3] == t0 and t[4] == t0
                        and t[5] == t0 and t[6] == t0 and t[7] == t0):
                    for a in range(8):
                        out[i, j, k, a] = 0.0
                    continue
                hz = z[k + 1] - z[k]
                kzd, kzo, mzd, mzo = 1.0 / hz, -1.0 / hz, hz / 3.0, hz / 6.0
                Te = 0.125 * (t[0] + t[1] + t[2] + t[3] + t[4] + t[5] + t[6] + t[7])
                ph = 0.125 * (phi[i, j, k] + phi[i, j, k + 1] + phi[i, j + 1, k] + phi[i, j + 1, k + 1]
                              + phi[i + 1, j, k] + phi[i + 1, j, k + 1] + phi[i + 1, j + 1, k]
                              + phi[i + 1, j + 1, k + 1])
                ke = _grid_interp(Te, Tg0, dTg, ksolid) * ((1.0 - ph) * sfield[i, j, k] + ph * kdfield[i, j, k])
                u = _az(mzd, mzo, t)
                v = _az(kzd, kzo, t)
                r = _add(_ax(kxd, kxo, _ay(myd, myo, u)),
                         _ax(mxd, mxo, _add(_ay(kyd, kyo, u), _ay(myd, myo, v))))
                for a in range(8):
                    out[i, j, k, a] = ke * r[a]


@njit(inline="always")
def _invert_enthalpy(h, T_guess, Tg0, dTg, hgrid):
    n = hgrid.shape[0]
    if h <= hgrid[0]:
        return Tg0 + (h - hgrid[0]) / (hgrid[1] - hgrid[0]) * dTg
    if h >= hgrid[n - 1]:
        return Tg0 + (n - 1) * dTg + (h - hgrid[n - 1]) / (hgrid[n - 1] - hgrid[n - 2]) * dTg
    lo, hi = 0, n - 1
    g = int((T_guess - Tg0) / dTg)
    if 0 <= g < n - 1:  # bracket around the previous temperature first
        a, b = max(0, g - 32), min(n - 1, g + 33)
        if hgrid[a] <= h <= hgrid[b]:
            lo, hi = a, b
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if hgrid[mid] <= h:
            lo = mid
        else:
            hi = mid
    f = (h - hgrid[lo]) / (hgrid[hi] - hgrid[lo])
    return Tg0 + (lo + f) * dTg


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def node_pass(h, T, eflux, vx, vy, vz, dt, Ex, Ey, Ez, cinv, eps_sigma, hconv, Tamb,
              Tg0, dTg, hgrid, h_new, T_new, dTmax_i, loss_i):
    """Explicit enthalpy update of every node; returns per-x-slab max |dT| and top losses (J).

    Ez[i, j, k]: depth profile of node column (i, j); cinv = 1 / c_i, the inverse heat-capacity
    scale (nodal enthalpy H = c_i h_ref(T), so T = h_ref^-1(H / c_i)).
    """
    nx, ny, nz = T.shape
    ns = Ex.shape[0]
    TambK4 = (Tamb + KELVIN) ** 4
    for i in prange(nx):
        dmax = 0.0
        loss = 0.0
        for j in range(ny):
            for k in range(nz):
                r = 0.0
                for di in range(2):
                    ie = i - di
                    if ie < 0 or ie >= nx - 1:
                        continue
                    for dj in range(2):
                        je = j - dj
                        if je < 0 or je >= ny - 1:
                            continue
                        for dk in range(2):
                            ke = k - dk
                            if ke < 0 or ke >= nz - 1:
                                continue
                            r -= eflux[ie, je, ke, di * 4 + dj * 2 + dk]
                e = 0.0
                for s in range(ns):
                    e += Ex[s, i] * Ey[s, j]
                e *= Ez[i, j, k]
                q = 0.0
                if k == 0:
                    Tk = T[i, j, 0]
                    area = vx[i] * vy[j]
                    q = area * (eps_sigma * ((Tk + KELVIN) ** 4 - TambK4) + hconv * (Tk - Tamb))
                    loss += q * dt
                vol = vx[i] * vy[j] * vz[k]
                hn = h[i, j, k] + (dt * (r - q) + e) / vol
                h_new[i, j, k] = hn
                tn = _invert_enthalpy(hn * cinv[i, j, k], T[i, j, k], Tg0, dTg, hgrid)
                T_new[i, j, k] = tn
                d = abs(tn - T[i, j, k])
                if d > dmax:
                    dmax = d
        dTmax_i[i] = dmax
        loss_i[i] = loss


@njit(parallel=True, fastmath=True, cache=True, nogil=True)
def commit_pass(T, Tpeak, phi, T_on, T_end, T_watch, rising_i):
    """Peak temperature, consolidation (never decreases) and the count of nodes whose
    peak still rises above T_watch (the run ends when none does)."""
    nx, ny, nz = T.shape
    inv = 1.0 / (T_end - T_on)
    for i in prange(nx):
        c = 0
        for j in range(ny):
            for k in range(nz):
                t = T[i, j, k]
                if t > Tpeak[i, j, k]:
                    if t >= T_watch and t > Tpeak[i, j, k] + 1e-3:
                        c += 1
                    Tpeak[i, j, k] = t
                f = (t - T_on) * inv
                if f > 1.0:
                    f = 1.0
                if f > phi[i, j, k]:
                    phi[i, j, k] = f
        rising_i[i] = c


@njit(parallel=True, cache=True)
def gershgorin_rate(x, y, z, kmax_e, cap_node, top_coeff):
    """Upper bound of the largest eigenvalue of C^-1 K (1/s): the explicit step must stay below 2/it.

    kmax_e: per-element bound of k (W/m K); cap_node: per-node lower bound of the volumetric
    heat capacity (J/m^3 K).  Row sums of |K_e| for the factorised box element: |K1| rows sum
    to 2/h, M1 rows to h/2.
    """
    nx, ny, nz = len(x), len(y), len(z)
    best = np.zeros(nx)
    for i in prange(nx):
        m = 0.0
        for j in range(ny):
            for k in range(nz):
                s = 0.0
                vol = 0.0
                for di in range(2):
                    ie = i - di
                    if ie < 0 or ie >= nx - 1:
                        continue
                    hx = x[ie + 1] - x[ie]
                    for dj in range(2):
                        je = j - dj
                        if je < 0 or je >= ny - 1:
                            continue
                        hy = y[je + 1] - y[je]
                        for dk in range(2):
                            ke = k - dk
                            if ke < 0 or ke >= nz - 1:
                                continue
                            hz = z[ke + 1] - z[ke]
                            # |Kx My Mz| + ... row sum: (2/hx)(hy/2)(hz/2) + ...
                            s += kmax_e[ie, je, ke] * (2.0 / hx * hy * hz / 4.0 + 2.0 / hy * hx * hz / 4.0
                                         + 2.0 / hz * hx * hy / 4.0)
                            vol += hx * hy * hz / 8.0
                if k == 0:
                    s += top_coeff * vol / (0.5 * (z[1] - z[0]))
                rate = s / (cap_node[i, j, k] * vol)
                if rate > m:
                    m = rate
        best[i] = m
    return best.max()
