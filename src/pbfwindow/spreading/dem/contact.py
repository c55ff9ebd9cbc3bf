"""The contact law, composed of sub-models the way LAMMPS `pair granular` is.

    contact = normal (Hertz | JKR) + damping (Tsuji) + tangential (Mindlin + Coulomb)
              + rolling (constant torque | elastic-plastic spring)

Each sub-model is a small inlined function of the contact geometry, the relative
motion, the pair-table row and the contact's history row; `contact` evaluates them
in LAMMPS's order (geometry -> contact radius -> normal -> damping -> Coulomb limit
-> tangential -> rolling).  The engine owns neighbour search and history storage.

Formulas (SI):
* Hertz: F_el = 4 E* a^3 / (3 R*), a = sqrt(R* delta).
* JKR (Johnson, Kendall & Roberts 1971) with work of adhesion w (the material's
  `surface_energy_J_m2`, so that the pull-off force is 1.5 pi w R*):
  delta = a^2/R* - sqrt(2 pi w a / E*),  F = 4 E* a^3/(3 R*) - sqrt(8 pi w E* a^3).
  The contact forms at touch (delta = 0) and breaks at the pull-off overlap
  delta_c < 0 where d delta / d a = 0 (a_c^3 = pi w R*^2 / (8 E*)).  The contact
  radius is inverted in closed form (Ferrari's quartic in x = sqrt(a)).
* Damping (Tsuji 1992, the EDEM/LIGGGHTS Hertz-Mindlin form):
  F_d = -2 sqrt(5/6) beta sqrt(S m*) v, beta = ln e / sqrt(ln^2 e + pi^2),
  S_n = 2 E* a, S_t = 8 G* a.  S_n is built from the elastic (Hertz) contact
  radius, never from the cohesive total force, so it stays real in tension.
* Mindlin tangential spring xi (history, rotated into the tangent plane each step,
  incremented by the half-step tangential velocity), Coulomb limit mu |F_el + 2 F_c|
  with F_c = 1.5 pi w R* (Thornton & Yin 1991, as LAMMPS: adhesion raises the load
  that friction sees); F_c = 0 without JKR.  While sliding the spring keeps only the
  elastic part of the limited force, xi = -(F_t + eta_t v_t) / k_t (as LAMMPS).
* Rolling resistance, model 0 (default, EDEM type A): constant torque
  mu_r |F_el + 2 F_c| r_i opposing the rolling part of the relative angular
  velocity, capped so that it cannot reverse that rotation within one step.
  Model 1: elastic-plastic spring (Ai et al. 2011), k_r = 2.25 S_n mu_r^2 R*^2,
  limit mu_r R* |F_el + 2 F_c|.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .params import P_BETA, P_E, P_G, P_MU, P_MUR, P_W

# No 'nnan'/'ninf' so that NaN checks stay valid.
FM = {"nsz", "arcp", "contract", "afn"}
SQ56 = math.sqrt(5.0 / 6.0)
HIST = 7   # xi(3), rolling angle(3), contact-active flag
ROLLING_CONSTANT, ROLLING_EPSD = 0, 1


# ----------------------------------------------------------------------------- JKR closed forms
# The one home of the JKR relations (the LAMMPS mapping uses them too); argument order
# (..., R*, E*, w) everywhere.

@njit(cache=True, fastmath=FM)
def jkr_overlap(a, R, E, w):
    """Overlap for contact radius a: delta = a^2/R* - sqrt(2 pi w a / E*)."""
    return a * a / R - np.sqrt(2.0 * math.pi * w * a / E)


@njit(cache=True, fastmath=FM)
def jkr_force(a, R, E, w):
    """Normal force (positive = repulsive) for contact radius a."""
    return 4.0 * E * a * a * a / (3.0 * R) - np.sqrt(8.0 * math.pi * w * E * a * a * a)


@njit(cache=True, fastmath=FM)
def jkr_pulloff_overlap(R, E, w):
    """Overlap (negative) at which a contact breaks under displacement control."""
    if w <= 0.0:
        return 0.0
    a3 = math.pi * w * R * R / (8.0 * E)
    a = a3 ** (1.0 / 3.0)
    return a * a / R - math.sqrt(2.0 * math.pi * w * a / E)


def jkr_pulloff_force(R, w):
    """Force-controlled pull-off force 1.5 pi w R* (positive number)."""
    return 1.5 * math.pi * w * R


@njit(cache=True, fastmath=FM)
def jkr_contact_radius(delta, R, E, w):
    """Stable-branch contact radius a(delta), closed form.

    With x = sqrt(a): x^4 + p x + q = 0, p = -c R, q = -delta R, c = sqrt(2 pi w/E).
    Ferrari: m solves m^3 + delta R m - c^2 R^2/8 = 0 (m > 0), then
    x = (sqrt(2m) + sqrt(-2m + 2 c R / sqrt(2m))) / 2.
    """
    if w <= 0.0:
        return math.sqrt(R * max(delta, 0.0))
    c = math.sqrt(2.0 * math.pi * w / E)
    P = delta * R
    Q = -(c * R) ** 2 / 8.0
    disc = 0.25 * Q * Q + P * P * P / 27.0
    if disc >= 0.0:
        s = math.sqrt(disc)
        m = np.cbrt(-0.5 * Q + s) + np.cbrt(-0.5 * Q - s)
    else:  # three real roots (delta < 0): the largest one
        r = math.sqrt(-P / 3.0)
        arg = 1.5 * Q / P * math.sqrt(-3.0 / P)
        arg = min(1.0, max(-1.0, arg))
        m = 2.0 * r * math.cos(math.acos(arg) / 3.0)
    sm = math.sqrt(2.0 * m)
    x = 0.5 * (sm + math.sqrt(max(0.0, -2.0 * m + 2.0 * c * R / sm)))
    return x * x


# ----------------------------------------------------------------------------- sub-models
@njit(inline="always", fastmath=FM)
def normal_force(delta, R, E, w):
    """Normal sub-model: JKR if w > 0, else Hertz.  Returns (a, F_el, load for friction)."""
    if w > 0.0:
        a = jkr_contact_radius(delta, R, E, w)
        fel = jkr_force(a, R, E, w)
        return a, fel, abs(fel + 3.0 * math.pi * w * R)
    a = math.sqrt(R * delta)
    fel = 4.0 * E * a * a * a / (3.0 * R)
    return a, fel, fel


@njit(inline="always", fastmath=FM)
def tsuji_damping(beta, stiffness, meff):
    """Damping sub-model: the coefficient eta of F_d = -eta v (EDEM/Tsuji form)."""
    return -2.0 * SQ56 * beta * math.sqrt(stiffness * meff)


@njit(inline="always", fastmath=FM)
def mindlin_tangential(nx, ny, nz, vtx, vty, vtz, hx, hy, hz, kt, etat, fmax, dt, h):
    """Tangential sub-model: Mindlin spring (history h[0:3]) + damping, Coulomb-limited.

    v_t (full step) drives the damping, the half-step h-velocity the spring increment.
    Returns the tangential force on i.
    """
    x0, x1, x2 = h[0], h[1], h[2]
    old = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    xn = x0 * nx + x1 * ny + x2 * nz
    x0 -= xn * nx
    x1 -= xn * ny
    x2 -= xn * nz
    new = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if new > 0.0:
        s = old / new
        x0 *= s
        x1 *= s
        x2 *= s
    hn = hx * nx + hy * ny + hz * nz
    x0 += (hx - hn * nx) * dt
    x1 += (hy - hn * ny) * dt
    x2 += (hz - hn * nz) * dt
    ftx = -kt * x0 - etat * vtx
    fty = -kt * x1 - etat * vty
    ftz = -kt * x2 - etat * vtz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    if ft > fmax:
        s = fmax / ft
        ftx *= s
        fty *= s
        ftz *= s
        if kt > 0.0:   # sliding: the spring keeps only the elastic part of the force
            x0 = -(ftx + etat * vtx) / kt
            x1 = -(fty + etat * vty) / kt
            x2 = -(ftz + etat * vtz) / kt
    h[0], h[1], h[2] = x0, x1, x2
    return ftx, fty, ftz


@njit(inline="always", fastmath=FM)
def rolling_torque(nx, ny, nz, wx, wy, wz, li, lj, inv_Ii, inv_Ij, kn, Reff, mur, fload,
                   model, dt, h):
    """Rolling sub-model on the rolling part of w = omega_i - omega_j.

    Returns (torque on i, torque on j) as 6 numbers; model 1 keeps its angle in h[3:6].
    """
    wn = wx * nx + wy * ny + wz * nz
    rx = wx - wn * nx
    ry = wy - wn * ny
    rz = wz - wn * nz
    if model == ROLLING_CONSTANT:
        wr = math.sqrt(rx * rx + ry * ry + rz * rz)
        if wr <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        m = mur * fload
        cap = 0.5 * wr / (dt * (li * inv_Ii + lj * inv_Ij) + 1e-300)
        if m > cap:
            m = cap
        return (-m * li * rx / wr, -m * li * ry / wr, -m * li * rz / wr,
                m * lj * rx / wr, m * lj * ry / wr, m * lj * rz / wr)
    t0, t1, t2 = h[3], h[4], h[5]
    tn = t0 * nx + t1 * ny + t2 * nz
    t0 = t0 - tn * nx + rx * dt
    t1 = t1 - tn * ny + ry * dt
    t2 = t2 - tn * nz + rz * dt
    kr = 2.25 * kn * mur * mur * Reff * Reff
    mx = -kr * t0
    my = -kr * t1
    mz = -kr * t2
    mm = math.sqrt(mx * mx + my * my + mz * mz)
    lim = mur * Reff * fload
    if mm > lim and kr > 0.0:
        s = lim / mm
        mx *= s
        my *= s
        mz *= s
        t0 = -mx / kr
        t1 = -my / kr
        t2 = -mz / kr
    h[3], h[4], h[5] = t0, t1, t2
    return mx, my, mz, -mx, -my, -mz


# ----------------------------------------------------------------------------- composed law
@njit(cache=True, fastmath=FM)
def contact(nx, ny, nz, delta, li, lj, Reff, meff, inv_Ii, inv_Ij,
            vx, vy, vz, hx, hy, hz, wx, wy, wz, par, rolling_model, dt, h):
    """Force on i and torques on i and j of one contact; updates history row h.

    n points from j to i; delta = overlap (>0 compressed); li, lj = distances
    from the centres to the contact point; v = relative velocity of i's surface
    w.r.t. j's at the contact (predicted full step: damping), hv = the same at the
    half step (the spring's increment); w = omega_i - omega_j; par = pair-table row.
    Returns (fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, in_contact).
    """
    E = par[P_E]
    wadh = par[P_W]
    if h[6] == 0.0:
        if delta < 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
        h[6] = 1.0
    elif delta < 0.0:
        dc = jkr_pulloff_overlap(Reff, E, wadh)
        if delta <= dc or wadh <= 0.0:
            for k in range(HIST):
                h[k] = 0.0
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
    a, fel, fload = normal_force(delta, Reff, E, wadh)
    beta = par[P_BETA]
    kn = 2.0 * E * a
    vn = vx * nx + vy * ny + vz * nz
    fn = fel - tsuji_damping(beta, kn, meff) * vn
    kt = 8.0 * par[P_G] * a
    ftx, fty, ftz = mindlin_tangential(nx, ny, nz, vx - vn * nx, vy - vn * ny, vz - vn * nz,
                                       hx, hy, hz, kt, tsuji_damping(beta, kt, meff),
                                       par[P_MU] * fload, dt, h)
    # torque of the tangential force: lever -li n for i, +lj n for j (force -ft)
    cx = ny * ftz - nz * fty
    cy = nz * ftx - nx * ftz
    cz = nx * fty - ny * ftx
    tix, tiy, tiz = -li * cx, -li * cy, -li * cz
    tjx, tjy, tjz = -lj * cx, -lj * cy, -lj * cz
    mur = par[P_MUR]
    if mur > 0.0:
        ri0, ri1, ri2, rj0, rj1, rj2 = rolling_torque(nx, ny, nz, wx, wy, wz, li, lj, inv_Ii,
                                                      inv_Ij, kn, Reff, mur, fload,
                                                      rolling_model, dt, h)
        tix += ri0
        tiy += ri1
        tiz += ri2
        tjx += rj0
        tjy += rj1
        tjz += rj2
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, tix, tiy, tiz, tjx, tjy, tjz, True
