"""Numba kernels of the DEM engine: neighbour lists, forces, integration.

Data layout (structure of arrays).  Spheres s belong to rigid bodies b (a free
sphere is a body of one sphere; a fibre is a clump body); the spheres of body b
are s = bs[b] .. bs[b+1]-1.  One time step is three parallel loops:

1. bodies: half-kick, drift, quaternion update, sphere positions, the
   predicted full-step velocities v + dt a / 2 (seen by the damping) and the
   half-step velocities v^(n+1/2) (seen by the tangential spring: its increment
   v_t dt is then exactly the surface displacement of the step, second order);
2. spheres i over their half neighbour list (j > i): one contact per list slot,
   its force written into that slot only (race-free; history kept per slot),
   plus the wall contacts of i;
3. bodies: gather slot forces of their spheres (own slots +, transposed slots -),
   wall forces, gravity, torques about the centre of mass.

Integration is velocity Verlet for translation and, for angular momentum L in
the world frame, a kick-rotate-kick scheme whose rotation is an implicit
midpoint step of the quaternion (symmetric, norm-preserving).  Periodic in y
with minimum image; results do not depend on the number of threads.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from ...periodic import minimum_image, wrap
from .contact import FM, HIST, contact, jkr_pulloff_overlap

# wall-slot indices
W_SUB, W_ROLL = 0, 1

#: the arrays `advance` works on, grouped (numba unpacks them once at the top: writes
#: through a namedtuple field inside a parallel loop would be lost)
Bodies = namedtuple("Bodies", "x v L q m Ip f t fixed active start isclump")
Spheres = namedtuple("Spheres", "x v w vh wh rad spec body off arm invm invI f t x0")
Pairs = namedtuple("Pairs", "start j hist tstart tslot f ti tj")
WallState = namedtuple("WallState", "hist substrate roller roller_x0 roller_z roller_R roller_u "
                                    "roller_omega")


@njit(cache=True, fastmath=FM)
def _qrot(q0, q1, q2, q3, x, y, z):
    """Rotate vector (x, y, z) by unit quaternion q (scalar first)."""
    tx = 2.0 * (q2 * z - q3 * y)
    ty = 2.0 * (q3 * x - q1 * z)
    tz = 2.0 * (q1 * y - q2 * x)
    return (x + q0 * tx + (q2 * tz - q3 * ty),
            y + q0 * ty + (q3 * tx - q1 * tz),
            z + q0 * tz + (q1 * ty - q2 * tx))


@njit(cache=True, fastmath=FM)
def _omega_world(q, Ip, L):
    """omega = R I^-1 R^T L for principal inertia Ip and orientation q."""
    bx, by, bz = _qrot(q[0], -q[1], -q[2], -q[3], L[0], L[1], L[2])
    return _qrot(q[0], q[1], q[2], q[3], bx / Ip[0], by / Ip[1], bz / Ip[2])


@njit(cache=True, fastmath=FM)
def _rotate_quat(q, Ip, L, dt, out):
    """Implicit-midpoint rotation of q under constant world angular momentum L."""
    m0, m1, m2, m3 = q[0], q[1], q[2], q[3]
    mid = np.empty(4)
    for _ in range(3):
        mid[0], mid[1], mid[2], mid[3] = m0, m1, m2, m3
        wx, wy, wz = _omega_world(mid, Ip, L)
        ang = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
        if ang > 0.0:
            s = math.sin(0.5 * ang) / (ang / dt)
            c = math.cos(0.5 * ang)
            ax, ay, az = wx * s, wy * s, wz * s
        else:
            c, ax, ay, az = 1.0, 0.0, 0.0, 0.0
        # out = dq (x) q
        n0 = c * q[0] - ax * q[1] - ay * q[2] - az * q[3]
        n1 = c * q[1] + ax * q[0] + ay * q[3] - az * q[2]
        n2 = c * q[2] - ax * q[3] + ay * q[0] + az * q[1]
        n3 = c * q[3] + ax * q[2] - ay * q[1] + az * q[0]
        out[0], out[1], out[2], out[3] = n0, n1, n2, n3
        m0, m1, m2, m3 = q[0] + n0, q[1] + n1, q[2] + n2, q[3] + n3
        nm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2 + m3 * m3)
        m0, m1, m2, m3 = m0 / nm, m1 / nm, m2 / nm, m3 / nm
    nm = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
    for k in range(4):
        out[k] /= nm


@njit(cache=True, fastmath=FM)
def _scan_cells(i, fill, found, k0, cid, nx, ny, nz, cell, ccount, cpart, sx, srad, sbody, bfixed,
                width, extra, cap):
    """Count the partners sphere i finds, writing them from slot k0 (fill=1; fill=2: the first
    `cap` only).  i looks for the spheres j within r_i + r_j + extra that are no larger than it
    (equal radii: j > i), so every pair is found once, by its larger sphere, whose reach
    2 r_i + extra covers it: a small sphere scans a few small cells, not the ring of cells the
    largest sphere of a broad size distribution needs."""
    c = cid[i]
    if c < 0:
        return 0
    iz = c % nz
    iy = (c // nz) % ny
    ix = c // (nz * ny)
    bi = sbody[i]
    fi = bfixed[bi]
    ri = srad[i]
    # a sphere m cells away along an axis is at least (m - 1) cells away
    rings = max(1, int(math.ceil((2.0 * ri + extra) / cell)))
    if 2 * rings + 1 >= ny:         # the reach wraps the periodic width: every y cell, once
        y0, y1 = 0, ny - 1
    else:
        y0, y1 = iy - rings, iy + rings
    k = k0
    for jx in range(max(0, ix - rings), min(nx - 1, ix + rings) + 1):
        for yy in range(y0, y1 + 1):
            jy = yy % ny
            for jz in range(max(0, iz - rings), min(nz - 1, iz + rings) + 1):
                cc = (jx * ny + jy) * nz + jz
                for q in range(ccount[cc], ccount[cc + 1]):
                    j = cpart[q]
                    rj = srad[j]
                    if rj > ri or (rj == ri and j <= i):
                        continue
                    bj = sbody[j]
                    if bj == bi or (fi != 0 and bfixed[bj] != 0):
                        continue
                    dx = sx[i, 0] - sx[j, 0]
                    dy = sx[i, 1] - sx[j, 1]
                    dy = minimum_image(dy, width)
                    dz = sx[i, 2] - sx[j, 2]
                    rc = ri + rj + extra
                    if dx * dx + dy * dy + dz * dz < rc * rc:
                        if fill == 1 or (fill == 2 and k - k0 < cap):
                            found[k] = j
                        k += 1
    return k - k0


@njit(cache=True, parallel=True, fastmath=FM)
def neighbour_list(sx, srad, sbody, bfixed, bactive, width, extra, old_start, old_j, old_hist):
    """Half Verlet list (j > i) from a cell list; copies contact history of kept pairs.

    Cut-off r_i + r_j + extra (extra = skin + largest JKR pull-off distance).  Each pair is
    found by its larger sphere (`_scan_cells`) in cells sized by the scan's estimated work,
    then filed under its lower index, rows sorted: the list does not depend on how it was found
    (the same list, and so the same trajectory, as a search from every sphere).
    Returns start (N+1), j (M), hist (M, HIST), tstart (N+1), tslot (M).
    """
    n = sx.shape[0]
    xlo, xhi, zlo, zhi = 1e300, -1e300, 1e300, -1e300
    act_r = np.empty(max(1, n))         # the active spheres: their radii and their extent
    nact = 0
    for i in range(n):
        if bactive[sbody[i]] == 0:
            continue
        act_r[nact] = srad[i]
        nact += 1
        xlo = min(xlo, sx[i, 0])
        xhi = max(xhi, sx[i, 0])
        zlo = min(zlo, sx[i, 2])
        zhi = max(zhi, sx[i, 2])
    if xhi < xlo:
        xlo = xhi = zlo = zhi = 0.0
    act_r = act_r[:nact] if nact > 0 else np.ones(1)
    # the cell size: the cheapest of a few, by the work the scan will do (cells visited, each
    # with the spheres in it), from the median pair's reach up to the largest sphere's
    c0 = 2.0 * np.median(act_r) + extra
    cmax = 2.0 * act_r.max() + extra
    cell, best = cmax, np.inf
    for k in range(8):
        c = min(c0 * 1.5 ** k, cmax)
        nx = max(1, int((xhi - xlo) / c) + 1)
        nz = max(1, int((zhi - zlo) / c) + 1)
        ny = max(1, int(width / c))
        if nx * ny * nz <= 8 * nact + 64:        # not a grid far larger than the spheres
            per = 1.0 + 2.0 * nact / (nx * ny * nz)
            work = 0.0
            for q in range(act_r.shape[0]):
                w = 2 * max(1, int(math.ceil((2.0 * act_r[q] + extra) / c))) + 1
                work += min(w, nx) * min(w, ny) * min(w, nz) * per
            if work < best:
                cell, best = c, work
        if c >= cmax:
            break
    nx = max(1, int((xhi - xlo) / cell) + 1)
    nz = max(1, int((zhi - zlo) / cell) + 1)
    ny = max(1, int(width / cell))
    cy = width / ny
    ncell = nx * ny * nz
    cid = np.empty(n, dtype=np.int64)
    for i in prange(n):
        if bactive[sbody[i]] == 0:
            cid[i] = -1
            continue
        ix = min(nx - 1, int((sx[i, 0] - xlo) / cell))
        iz = min(nz - 1, int((sx[i, 2] - zlo) / cell))
        yy = wrap(sx[i, 1], width)
        iy = min(ny - 1, int(yy / cy))
        cid[i] = (ix * ny + iy) * nz + iz
    ccount = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        if cid[i] >= 0:
            ccount[cid[i] + 1] += 1
    for c in range(ncell):
        ccount[c + 1] += ccount[c]
    cfill = ccount[:-1].copy()
    cpart = np.empty(max(1, ccount[ncell]), dtype=np.int64)
    for i in range(n):
        if cid[i] >= 0:
            cpart[cfill[cid[i]]] = i
            cfill[cid[i]] += 1
    # y cells are cy = width / ny >= cell wide: a reach of `rings` cells of `cell` is covered.
    # One pass writes up to `cap` partners per sphere (and counts them all); a second pass, with
    # exact offsets, only if some sphere found more
    cap = 16
    fcount = np.zeros(n + 1, dtype=np.int64)
    buf = np.empty(n * cap, dtype=np.int64)
    over = 0
    for i in prange(n):
        c = _scan_cells(i, 2, buf, i * cap, cid, nx, ny, nz, cell, ccount, cpart, sx, srad,
                        sbody, bfixed, width, extra, cap)
        fcount[i + 1] = c
        if c > cap:
            over += 1
    for i in range(n):
        fcount[i + 1] += fcount[i]
    found = np.empty(fcount[n], dtype=np.int64)
    if over > 0:
        for i in prange(n):
            _scan_cells(i, 1, found, fcount[i], cid, nx, ny, nz, cell, ccount, cpart, sx, srad,
                        sbody, bfixed, width, extra, 0)
    else:
        for i in prange(n):
            for q in range(fcount[i + 1] - fcount[i]):
                found[fcount[i] + q] = buf[i * cap + q]
    # file each pair under its lower index (the half list j > i)
    m = fcount[n]
    count = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        for k in range(fcount[i], fcount[i + 1]):
            count[min(i, found[k]) + 1] += 1
    for i in range(n):
        count[i + 1] += count[i]
    nfill = count[:-1].copy()
    nj = np.empty(m, dtype=np.int64)
    for i in range(n):
        for k in range(fcount[i], fcount[i + 1]):
            j = found[k]
            lo = min(i, j)
            nj[nfill[lo]] = max(i, j)
            nfill[lo] += 1
    # sort each row (deterministic order independent of cell layout) and copy history
    hist = np.zeros((m, HIST))
    for i in prange(n):
        a, b = count[i], count[i + 1]
        row = np.sort(nj[a:b])
        nj[a:b] = row
        oa, ob = old_start[i], old_start[i + 1]
        for k in range(a, b):
            j = nj[k]
            for q in range(oa, ob):
                if old_j[q] == j:
                    for h in range(HIST):
                        hist[k, h] = old_hist[q, h]
                    break
    tstart = np.zeros(n + 1, dtype=np.int64)
    for k in range(m):
        tstart[nj[k] + 1] += 1
    for i in range(n):
        tstart[i + 1] += tstart[i]
    tfill = tstart[:-1].copy()
    tslot = np.empty(m, dtype=np.int64)
    for i in range(n):
        for k in range(count[i], count[i + 1]):
            j = nj[k]
            tslot[tfill[j]] = k
            tfill[j] += 1
    return count, nj, hist, tstart, tslot


@njit(inline="always", fastmath=FM)
def _wall_contact(i, nx, nz, delta, ri, Rw, Reff, uwx, uwz, wwy, sv, sw, svh, swh, sinvm, sinvI,
                  pw, rolling_model, dt, wh, sf, st, ovr):
    """One wall contact of sphere i (substrate: n = +z, R_w = 0, at rest; roller: n in the
    x-z plane, surface velocity (uwx, 0, uwz), spin (0, wwy, 0)); adds force and torque to
    sphere i and returns the updated overlap ratio."""
    li = ri - 0.5 * delta        # contact point at -li n from the centre
    vcx = sv[i, 0] + sw[i, 1] * (-li * nz) - uwx
    vcy = sv[i, 1] + sw[i, 2] * (-li * nx) - sw[i, 0] * (-li * nz)
    vcz = sv[i, 2] - sw[i, 1] * (-li * nx) - uwz
    hcx = svh[i, 0] + swh[i, 1] * (-li * nz) - uwx
    hcy = svh[i, 1] + swh[i, 2] * (-li * nx) - swh[i, 0] * (-li * nz)
    hcz = svh[i, 2] - swh[i, 1] * (-li * nx) - uwz
    res = contact(nx, 0.0, nz, delta, li, Rw, Reff, 1.0 / sinvm[i], sinvI[i], 0.0,
                  vcx, vcy, vcz, hcx, hcy, hcz, sw[i, 0], sw[i, 1] - wwy, sw[i, 2], pw,
                  rolling_model, dt, wh)
    if res[9]:
        sf[i, 0] += res[0]
        sf[i, 1] += res[1]
        sf[i, 2] += res[2]
        st[i, 0] += res[3]
        st[i, 1] += res[4]
        st[i, 2] += res[5]
        if delta > 0.0:
            ovr = max(ovr, delta / ri)
    return ovr


@njit(cache=True, parallel=True, fastmath=FM)
def advance(nsteps, dt, t0, gravity, width, skin, rolling_model, bodies, spheres, pairs, walls,
            par, domain):
    """Advance up to nsteps; stop early when a sphere could move past skin/2 next step.

    Returns (steps_done, max_overlap_ratio, n_lost_new, list_stale): list_stale says the
    displacement trigger fired, so the list must be rebuilt before the next step.
    """
    bx, bv, bL, bq, bm, bIp, bf, bt, bfixed, bactive, bs, bisclump = bodies
    sx, sv, sw, svh, swh, srad, sspec, sbody, soff, sarm, sinvm, sinvI, sf, st, sx0 = spheres
    nstart, nj, hist, tstart, tslot, pf, pti, ptj = pairs
    whist, substrate_on, roller_on, roller_x0, roller_z, roller_R, roller_u, roller_omega = walls
    nb = bx.shape[0]
    n = sx.shape[0]
    S = par.shape[0] - 1
    half = 0.5 * dt
    lim = 0.5 * skin
    done = 0
    maxov = 0.0
    lost = 0
    for step in range(nsteps):
        t = t0 + step * dt
        # ---- 1. bodies: kick (old force), drift, rotate, place spheres ----
        disp = 0.0
        for b in prange(nb):
            if bactive[b] == 0 or bfixed[b] != 0:
                continue
            im = 1.0 / bm[b]
            ax = bf[b, 0] * im
            ay = bf[b, 1] * im
            az = bf[b, 2] * im
            bv[b, 0] += half * ax
            bv[b, 1] += half * ay
            bv[b, 2] += half * az
            bL[b, 0] += half * bt[b, 0]
            bL[b, 1] += half * bt[b, 1]
            bL[b, 2] += half * bt[b, 2]
            bx[b, 0] += dt * bv[b, 0]
            bx[b, 1] += dt * bv[b, 1]
            bx[b, 2] += dt * bv[b, 2]
            if bx[b, 1] >= width or bx[b, 1] < 0.0:
                bx[b, 1] = wrap(bx[b, 1], width)
            if (bx[b, 0] < domain[0] or bx[b, 0] > domain[1] or bx[b, 2] < domain[2]
                    or bx[b, 2] > domain[3]):
                bactive[b] = 0
                lost += 1
                continue
            # predicted full-step velocities for the force evaluation
            pvx = bv[b, 0] + half * ax
            pvy = bv[b, 1] + half * ay
            pvz = bv[b, 2] + half * az
            Lx = bL[b, 0] + half * bt[b, 0]
            Ly = bL[b, 1] + half * bt[b, 1]
            Lz = bL[b, 2] + half * bt[b, 2]
            if bisclump[b] != 0:
                qn = np.empty(4)
                _rotate_quat(bq[b], bIp[b], bL[b], dt, qn)
                for k in range(4):
                    bq[b, k] = qn[k]
                Lp = np.empty(3)
                Lp[0], Lp[1], Lp[2] = Lx, Ly, Lz
                wx, wy, wz = _omega_world(bq[b], bIp[b], Lp)
                hwx, hwy, hwz = _omega_world(bq[b], bIp[b], bL[b])
            else:
                wx, wy, wz = Lx / bIp[b, 0], Ly / bIp[b, 0], Lz / bIp[b, 0]
                hwx, hwy, hwz = bL[b, 0] / bIp[b, 0], bL[b, 1] / bIp[b, 0], bL[b, 2] / bIp[b, 0]
            for s in range(bs[b], bs[b + 1]):
                if bisclump[b] != 0:
                    rx, ry, rz = _qrot(bq[b, 0], bq[b, 1], bq[b, 2], bq[b, 3],
                                       soff[s, 0], soff[s, 1], soff[s, 2])
                else:
                    rx, ry, rz = 0.0, 0.0, 0.0
                sarm[s, 0], sarm[s, 1], sarm[s, 2] = rx, ry, rz
                sx[s, 0] = bx[b, 0] + rx
                sx[s, 1] = bx[b, 1] + ry
                sx[s, 2] = bx[b, 2] + rz
                sv[s, 0] = pvx + wy * rz - wz * ry
                sv[s, 1] = pvy + wz * rx - wx * rz
                sv[s, 2] = pvz + wx * ry - wy * rx
                sw[s, 0], sw[s, 1], sw[s, 2] = wx, wy, wz
                svh[s, 0] = bv[b, 0] + hwy * rz - hwz * ry
                svh[s, 1] = bv[b, 1] + hwz * rx - hwx * rz
                svh[s, 2] = bv[b, 2] + hwx * ry - hwy * rx
                swh[s, 0], swh[s, 1], swh[s, 2] = hwx, hwy, hwz
                ddx = sx[s, 0] - sx0[s, 0]
                ddy = sx[s, 1] - sx0[s, 1]
                ddy = minimum_image(ddy, width)
                ddz = sx[s, 2] - sx0[s, 2]
                # displacement since the list build, plus what the next step may add
                # (2 |v| dt): the list is rebuilt *before* any sphere exceeds skin/2
                vs = math.sqrt(sv[s, 0] ** 2 + sv[s, 1] ** 2 + sv[s, 2] ** 2)
                disp = max(disp, math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz) + 2.0 * dt * vs)
        # ---- 2. contacts ----
        rx0 = roller_x0 + roller_u * (t + dt)
        ovr = 0.0
        for i in prange(n):
            bi = sbody[i]
            if bactive[bi] == 0:      # removed (left the domain): its slots carry no force
                for k in range(nstart[i], nstart[i + 1]):
                    for c in range(3):
                        pf[k, c] = 0.0
                        pti[k, c] = 0.0
                        ptj[k, c] = 0.0
                continue
            ri = srad[i]
            xi0, xi1, xi2 = sx[i, 0], sx[i, 1], sx[i, 2]
            si = sspec[i]
            fixi = bfixed[bi] != 0
            for k in range(nstart[i], nstart[i + 1]):
                j = nj[k]
                pf[k, 0] = 0.0
                pf[k, 1] = 0.0
                pf[k, 2] = 0.0
                pti[k, 0] = 0.0
                pti[k, 1] = 0.0
                pti[k, 2] = 0.0
                ptj[k, 0] = 0.0
                ptj[k, 1] = 0.0
                ptj[k, 2] = 0.0
                bj = sbody[j]
                if bactive[bj] == 0:
                    continue
                rj = srad[j]
                dx = xi0 - sx[j, 0]
                dy = xi1 - sx[j, 1]
                dy = minimum_image(dy, width)
                dz = xi2 - sx[j, 2]
                d2 = dx * dx + dy * dy + dz * dz
                rs = ri + rj
                if hist[k, 6] == 0.0 and d2 >= rs * rs:
                    continue
                d = math.sqrt(d2)
                nx = dx / d
                ny = dy / d
                nz = dz / d
                delta = rs - d
                li = ri - 0.5 * delta
                lj = rj - 0.5 * delta
                vcx = (sv[i, 0] + sw[i, 1] * (-li * nz) - sw[i, 2] * (-li * ny)) - (
                    sv[j, 0] + sw[j, 1] * (lj * nz) - sw[j, 2] * (lj * ny))
                vcy = (sv[i, 1] + sw[i, 2] * (-li * nx) - sw[i, 0] * (-li * nz)) - (
                    sv[j, 1] + sw[j, 2] * (lj * nx) - sw[j, 0] * (lj * nz))
                vcz = (sv[i, 2] + sw[i, 0] * (-li * ny) - sw[i, 1] * (-li * nx)) - (
                    sv[j, 2] + sw[j, 0] * (lj * ny) - sw[j, 1] * (lj * nx))
                hcx = (svh[i, 0] + swh[i, 1] * (-li * nz) - swh[i, 2] * (-li * ny)) - (
                    svh[j, 0] + swh[j, 1] * (lj * nz) - swh[j, 2] * (lj * ny))
                hcy = (svh[i, 1] + swh[i, 2] * (-li * nx) - swh[i, 0] * (-li * nz)) - (
                    svh[j, 1] + swh[j, 2] * (lj * nx) - swh[j, 0] * (lj * nz))
                hcz = (svh[i, 2] + swh[i, 0] * (-li * ny) - swh[i, 1] * (-li * nx)) - (
                    svh[j, 2] + swh[j, 0] * (lj * ny) - swh[j, 1] * (lj * nx))
                Reff = ri * rj / rs
                imi = sinvm[i]
                imj = sinvm[j]
                meff = 1.0 / (imi + imj)
                res = contact(nx, ny, nz, delta, li, lj, Reff, meff, sinvI[i], sinvI[j],
                              vcx, vcy, vcz, hcx, hcy, hcz, sw[i, 0] - sw[j, 0], sw[i, 1] - sw[j, 1],
                              sw[i, 2] - sw[j, 2], par[si, sspec[j]], rolling_model, dt, hist[k])
                if res[9]:
                    pf[k, 0], pf[k, 1], pf[k, 2] = res[0], res[1], res[2]
                    pti[k, 0], pti[k, 1], pti[k, 2] = res[3], res[4], res[5]
                    ptj[k, 0], ptj[k, 1], ptj[k, 2] = res[6], res[7], res[8]
                    if delta > 0.0:
                        ovr = max(ovr, delta / min(ri, rj))
            # walls
            sf[i, 0] = 0.0
            sf[i, 1] = 0.0
            sf[i, 2] = 0.0
            st[i, 0] = 0.0
            st[i, 1] = 0.0
            st[i, 2] = 0.0
            if fixi:
                continue
            pw = par[si, S]
            if substrate_on:
                delta = ri - xi2
                if delta > 0.0 or whist[i, W_SUB, 6] != 0.0:
                    ovr = _wall_contact(i, 0.0, 1.0, delta, ri, 0.0, ri, 0.0, 0.0,
                                        0.0, sv, sw, svh, swh, sinvm, sinvI, pw, rolling_model,
                                        dt, whist[i, W_SUB], sf, st, ovr)
            if roller_on:
                ex = xi0 - rx0
                ez = xi2 - roller_z
                d = math.sqrt(ex * ex + ez * ez)
                delta = roller_R + ri - d
                if delta > 0.0 or whist[i, W_ROLL, 6] != 0.0:
                    nx = ex / d
                    nz = ez / d
                    # roller surface velocity at the contact: u ex + Omega x (R n), Omega = (0,-w,0)
                    ovr = _wall_contact(i, nx, nz, delta, ri, roller_R,
                                        ri * roller_R / (ri + roller_R),
                                        roller_u - roller_omega * roller_R * nz,
                                        roller_omega * roller_R * nx, -roller_omega,
                                        sv, sw, svh, swh, sinvm, sinvI, pw, rolling_model, dt,
                                        whist[i, W_ROLL], sf, st, ovr)
        maxov = max(maxov, ovr)
        # ---- 3. bodies: gather forces, gravity, second half-kick ----
        for b in prange(nb):
            if bactive[b] == 0 or bfixed[b] != 0:
                continue
            fx = bm[b] * gravity[0]
            fy = bm[b] * gravity[1]
            fz = bm[b] * gravity[2]
            tx = 0.0
            ty = 0.0
            tz = 0.0
            for s in range(bs[b], bs[b + 1]):
                gx, gy, gz = sf[s, 0], sf[s, 1], sf[s, 2]
                hx, hy, hz = st[s, 0], st[s, 1], st[s, 2]
                for k in range(nstart[s], nstart[s + 1]):
                    gx += pf[k, 0]
                    gy += pf[k, 1]
                    gz += pf[k, 2]
                    hx += pti[k, 0]
                    hy += pti[k, 1]
                    hz += pti[k, 2]
                for q in range(tstart[s], tstart[s + 1]):
                    k = tslot[q]
                    gx -= pf[k, 0]
                    gy -= pf[k, 1]
                    gz -= pf[k, 2]
                    hx += ptj[k, 0]
                    hy += ptj[k, 1]
                    hz += ptj[k, 2]
                rx, ry, rz = sarm[s, 0], sarm[s, 1], sarm[s, 2]
                fx += gx
                fy += gy
                fz += gz
                tx += hx + ry * gz - rz * gy
                ty += hy + rz * gx - rx * gz
                tz += hz + rx * gy - ry * gx
            bf[b, 0], bf[b, 1], bf[b, 2] = fx, fy, fz
            bt[b, 0], bt[b, 1], bt[b, 2] = tx, ty, tz
            im = 1.0 / bm[b]
            bv[b, 0] += half * fx * im
            bv[b, 1] += half * fy * im
            bv[b, 2] += half * fz * im
            bL[b, 0] += half * tx
            bL[b, 1] += half * ty
            bL[b, 2] += half * tz
        done = step + 1
        if disp > lim:
            return done, maxov, lost, True
    return done, maxov, lost, False


@njit(cache=True, parallel=True)
def kinetic_energy(bv, bL, bq, bm, bIp, bfixed, bactive, bisclump):
    """Translational + rotational kinetic energy of the free bodies."""
    e = 0.0
    for b in prange(bv.shape[0]):
        if bactive[b] == 0 or bfixed[b] != 0:
            continue
        et = 0.5 * bm[b] * (bv[b, 0] ** 2 + bv[b, 1] ** 2 + bv[b, 2] ** 2)
        if bisclump[b] != 0:
            wx, wy, wz = _omega_world(bq[b], bIp[b], bL[b])
            er = 0.5 * (wx * bL[b, 0] + wy * bL[b, 1] + wz * bL[b, 2])
        else:
            er = 0.5 * (bL[b, 0] ** 2 + bL[b, 1] ** 2 + bL[b, 2] ** 2) / bIp[b, 0]
        e += et + er
    return e


@njit(cache=True)
def all_finite(a):
    for v in a.ravel():
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def max_pulloff(par, rmax):
    """Largest |JKR pull-off overlap| over the pair table for radii <= rmax."""
    m = 0.0
    for i in range(par.shape[0]):
        for j in range(par.shape[1]):
            if par[i, j, 0] > 0.0:
                m = max(m, -jkr_pulloff_overlap(rmax, par[i, j, 0], par[i, j, 5]))
    return m
