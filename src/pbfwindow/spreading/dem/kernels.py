"""Numba kernels of the DEM engine: forces and integration.

Data layout (structure of arrays).  Spheres s belong to rigid bodies b (a free
sphere is a body of one sphere; a fibre is a clump body); the spheres of body b
are s = bs[b] .. bs[b+1]-1.  One time step is three parallel loops:

1. `_drift` (bodies): half-kick, drift, quaternion update, sphere positions, the
   predicted full-step velocities v + dt a / 2 (seen by the damping) and the
   half-step velocities v^(n+1/2) (seen by the tangential spring: its increment
   v_t dt is then exactly the surface displacement of the step, second order);
2. `_contacts` (spheres i): over the half neighbour list (j > i), one contact per list
   slot, its force written into that slot only (race-free; history kept per slot), then
   the wall contacts of i; each through the case's contact law (`law.compose.evaluate`),
   in parallel blocks of spheres, each a serial loop (`_contacts_of`, see CONTACT_BLOCK);
3. `_kick` (bodies): gather slot forces of their spheres (own slots +, transposed slots -),
   wall forces, gravity, torques about the centre of mass; the second half-kick.

Held spheres (the base, frozen bodies) are not integrated, but they are not out of reach:
`advance` ends its chunk at the first step where the roller touches a held sphere or a moving
sphere overlaps a held one by more than GIVE_WAY_OVERLAP of the smaller radius, so that the
engine can let the held body give way (`Dem.give_way`) before the overlap grows.  A base sphere
that gave way moves on a tether to its anchor (`_pull_tethers`, a spring-dashpot force).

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
from .law import ACTIVE
from .law.compose import evaluate
from .law.kinematics import FM, Partner, contact_kinematics, own_state, point_velocity

# wall-slot indices
W_SUB, W_ROLL = 0, 1
#: a held sphere gives way when a moving sphere overlaps it by more than this fraction of the
#: smaller radius (docs/dem.md "Held spheres give way"; the guard's limit is 0.5)
GIVE_WAY_OVERLAP = 0.25

#: the arrays the kernels work on, grouped.  A parallel kernel reads each field into a local
#: at its top, one per statement: writes through a field read, or a tuple unpacked, inside a
#: parallel function are lost (numba 0.68; tests/spreading/dem/test_dem_engine.py)
Bodies = namedtuple("Bodies", "x v L q m Ip f t fixed active start isclump")
Spheres = namedtuple("Spheres", "x v w vh wh rad spec body off arm invm invI f t x0")
Pairs = namedtuple("Pairs", "start j hist tstart tslot f ti tj")
#: the tethered spheres (Dem.give_way) and every sphere's tether: stiffness, damping, anchor
Tethers = namedtuple("Tethers", "sphere k c anchor")
WallState = namedtuple("WallState", "hist substrate roller roller_x0 roller_z roller_R roller_u "
                                    "roller_omega")
#: the step's constants: time step, clock, gravity, periodic width, Verlet skin, the box a body
#: may not leave (x0, x1, z0, z1), the law's pair table and each body's air-drag coefficient
#: c_b (kg/s: Stokes drag F = -c_b v against still air; an empty array: no drag)
Setup = namedtuple("Setup", "dt t0 gravity width skin domain par drag")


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


@njit(cache=True, parallel=True, fastmath=FM)
def _drift(setup, bodies, spheres):
    """Half-kick (old force), drift, rotate and place the spheres of every free body.

    Returns (the largest sphere displacement since the list build plus what the next step
    may add, the bodies that left the domain and were removed)."""
    bx = bodies.x
    bv = bodies.v
    bL = bodies.L
    bq = bodies.q
    bm = bodies.m
    bIp = bodies.Ip
    bf = bodies.f
    bt = bodies.t
    bfixed = bodies.fixed
    bactive = bodies.active
    bs = bodies.start
    bisclump = bodies.isclump
    sx = spheres.x
    sv = spheres.v
    sw = spheres.w
    svh = spheres.vh
    swh = spheres.wh
    soff = spheres.off
    sarm = spheres.arm
    sx0 = spheres.x0
    dt = setup.dt
    width = setup.width
    domain = setup.domain
    half = 0.5 * dt
    disp = 0.0
    lost = 0
    for b in prange(bx.shape[0]):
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
    return disp, lost


@njit(inline="always", fastmath=FM)
def _add_force(sf, st, i, f):
    """Add a contact's force and torque on i to sphere i's sums."""
    sf[i, 0] += f.fx
    sf[i, 1] += f.fy
    sf[i, 2] += f.fz
    st[i, 0] += f.tix
    st[i, 1] += f.tiy
    st[i, 2] += f.tiz


@njit(inline="always", fastmath=FM)
def _slot_force(pf, pti, ptj, k, f):
    """Write one pair contact's force and torques into its slot k."""
    pf[k, 0], pf[k, 1], pf[k, 2] = f.fx, f.fy, f.fz
    pti[k, 0], pti[k, 1], pti[k, 2] = f.tix, f.tiy, f.tiz
    ptj[k, 0], ptj[k, 1], ptj[k, 2] = f.tjx, f.tjy, f.tjz


@njit(inline="always", fastmath=FM)
def _clear_slot(pf, pti, ptj, k):
    for c in range(3):
        pf[k, c] = 0.0
        pti[k, c] = 0.0
        ptj[k, c] = 0.0


@njit(cache=True, fastmath=FM)
def _pull_tethers(setup, spheres, tethers):
    """Add to each tethered sphere's force its spring-dashpot to its anchor (after `_contacts`;
    a loop of its own, over the few tethered spheres: in `_contacts` even a branch never taken
    that writes the force halves the kernel's speed, measured)."""
    sx, sv, sf = spheres.x, spheres.v, spheres.f
    k, c, anchor = tethers.k, tethers.c, tethers.anchor
    for i in tethers.sphere:
        sf[i, 0] -= k[i] * (sx[i, 0] - anchor[i, 0]) + c[i] * sv[i, 0]
        sf[i, 1] -= k[i] * minimum_image(sx[i, 1] - anchor[i, 1], setup.width) + c[i] * sv[i, 1]
        sf[i, 2] -= k[i] * (sx[i, 2] - anchor[i, 2]) + c[i] * sv[i, 2]


#: spheres per task of `_contacts`: the parallel loop runs over blocks of this many, each a
#: serial loop (`_contacts_of`).  Why the loop is one function that reads every array once, at
#: its top: numba counts references on each array read out of a tuple, and passes a tuple of
#: arrays to a function that is not inlined by value, ~30 arrays per call; done per sphere (and
#: inlining into a parallel loop loses writes in numba 0.68) that made the step 4x slower than
#: the fused kernel of a7d12e5 (measured, benchmarks/bench_dem.py).
CONTACT_BLOCK = 64


@njit(fastmath=FM)
def _contacts_of(law, span, t, setup, bodies, spheres, pairs, walls):
    """The contacts of spheres span[0] .. span[1]-1: list slots (each written into its own
    slot), then the substrate (z = 0, n = +z, at rest) and the roller (axis along y at x(t), z;
    surface velocity u e_x + Omega x R n, Omega = (0, -omega, 0)).  Returns the largest overlap
    ratio, the largest with a held partner (inverse mass 0), and how many held spheres the
    roller touches."""
    bfixed = bodies.fixed
    bactive = bodies.active
    sx = spheres.x
    sv = spheres.v
    sw = spheres.w
    svh = spheres.vh
    swh = spheres.wh
    srad = spheres.rad
    sspec = spheres.spec
    sbody = spheres.body
    sinvm = spheres.invm
    sinvI = spheres.invI
    sf = spheres.f
    st = spheres.t
    nstart = pairs.start
    nj = pairs.j
    hist = pairs.hist
    pf = pairs.f
    pti = pairs.ti
    ptj = pairs.tj
    par = setup.par
    width = setup.width
    dt = setup.dt
    wall = par.shape[0] - 1
    whist = walls.hist
    substrate_on = walls.substrate
    roller_on = walls.roller
    roller_x = walls.roller_x0 + walls.roller_u * t
    roller_z = walls.roller_z
    roller_R = walls.roller_R
    roller_u = walls.roller_u
    roller_omega = walls.roller_omega
    ovr = 0.0
    hov = 0.0
    touch = 0
    for i in range(span[0], span[1]):
        bi = sbody[i]
        if bactive[bi] == 0:      # removed (left the domain): its slots carry no force
            for k in range(nstart[i], nstart[i + 1]):
                _clear_slot(pf, pti, ptj, k)
            continue
        own = own_state(sv, sw, svh, swh, srad, sinvI, i)
        ri = srad[i]
        xi0, xi1, xi2 = sx[i, 0], sx[i, 1], sx[i, 2]
        si = sspec[i]
        for k in range(nstart[i], nstart[i + 1]):
            j = nj[k]
            _clear_slot(pf, pti, ptj, k)
            if bactive[sbody[j]] == 0:
                continue
            rj = srad[j]
            dx = xi0 - sx[j, 0]
            dy = minimum_image(xi1 - sx[j, 1], width)
            dz = xi2 - sx[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            rs = ri + rj
            if hist[k, ACTIVE] == 0.0 and d2 >= rs * rs:
                continue
            d = math.sqrt(d2)
            nx, ny, nz = dx / d, dy / d, dz / d
            delta = rs - d
            lj = rj - 0.5 * delta
            ux, uy, uz = point_velocity(sv, sw, j, lj * nx, lj * ny, lj * nz)
            hx, hy, hz = point_velocity(svh, swh, j, lj * nx, lj * ny, lj * nz)
            partner = Partner(lj, ri * rj / rs, 1.0 / (sinvm[i] + sinvm[j]), sinvI[j], ux, uy, uz,
                              hx, hy, hz, sw[j, 0], sw[j, 1], sw[j, 2])
            f = evaluate(law, contact_kinematics(own, (nx, ny, nz), delta, partner, dt), par[si, sspec[j]],
                         hist[k])
            if f.touching:
                _slot_force(pf, pti, ptj, k, f)
                if delta > 0.0:
                    ovr = max(ovr, delta / min(ri, rj))
                    if sinvm[i] == 0.0 or sinvm[j] == 0.0:
                        hov = max(hov, delta / min(ri, rj))
        for c in range(3):
            sf[i, c] = 0.0
            st[i, c] = 0.0
        if bfixed[bi] != 0:       # held: no wall contact, but does the roller reach it?
            if roller_on:
                ex = xi0 - roller_x
                ez = xi2 - roller_z
                rr = roller_R + ri
                if ex * ex + ez * ez < rr * rr:
                    touch += 1
            continue
        if substrate_on:
            delta = ri - xi2
            if delta > 0.0 or whist[i, W_SUB, ACTIVE] != 0.0:
                floor = Partner(0.0, ri, 1.0 / sinvm[i], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                kin = contact_kinematics(own, (0.0, 0.0, 1.0), delta, floor, dt)
                f = evaluate(law, kin, par[si, wall], whist[i, W_SUB])
                if f.touching:
                    _add_force(sf, st, i, f)
                    ovr = max(ovr, max(kin.delta, 0.0) / ri)
        if roller_on:
            ex = xi0 - roller_x
            ez = xi2 - roller_z
            d = math.sqrt(ex * ex + ez * ez)
            delta = roller_R + ri - d
            if delta > 0.0 or whist[i, W_ROLL, ACTIVE] != 0.0:
                nx, nz = ex / d, ez / d
                ux, uz = roller_u - roller_omega * roller_R * nz, roller_omega * roller_R * nx
                roller = Partner(roller_R, ri * roller_R / (ri + roller_R), 1.0 / sinvm[i], 0.0, ux, 0.0, uz,
                                 ux, 0.0, uz, 0.0, -roller_omega, 0.0)
                kin = contact_kinematics(own, (nx, 0.0, nz), delta, roller, dt)
                f = evaluate(law, kin, par[si, wall], whist[i, W_ROLL])
                if f.touching:
                    _add_force(sf, st, i, f)
                    ovr = max(ovr, max(kin.delta, 0.0) / ri)
    return ovr, hov, touch


@njit(cache=True, parallel=True, fastmath=FM)
def _contacts(law, t, setup, bodies, spheres, pairs, walls):
    """Every contact at time t, in blocks of CONTACT_BLOCK spheres (`_contacts_of`); returns
    the largest overlap ratio, the largest with a held partner, and how many held spheres the
    roller touches."""
    n = spheres.x.shape[0]
    blocks = (n + CONTACT_BLOCK - 1) // CONTACT_BLOCK
    ovr = np.zeros(blocks)
    hov = np.zeros(blocks)
    touch = np.zeros(blocks, np.int64)
    for b in prange(blocks):
        span = (b * CONTACT_BLOCK, min(n, (b + 1) * CONTACT_BLOCK))
        o, h, c = _contacts_of(law, span, t, setup, bodies, spheres, pairs, walls)
        ovr[b] = o
        hov[b] = h
        touch[b] = c
    if blocks == 0:
        return 0.0, 0.0, 0
    return ovr.max(), hov.max(), touch.sum()


@njit(cache=True, parallel=True, fastmath=FM)
def _kick(setup, bodies, spheres, pairs):
    """Gather every free body's forces and torques (slots, walls, gravity, air drag) and half-kick it.

    The drag -c_b v acts on the predicted full-step velocity v^(n+1/2) + dt a^n / 2 (the
    velocity the contact damping sees), so a body at its terminal velocity stays there exactly."""
    bx = bodies.x
    bv = bodies.v
    bL = bodies.L
    bm = bodies.m
    bf = bodies.f
    bt = bodies.t
    bfixed = bodies.fixed
    bactive = bodies.active
    bs = bodies.start
    sf = spheres.f
    st = spheres.t
    sarm = spheres.arm
    nstart = pairs.start
    tstart = pairs.tstart
    tslot = pairs.tslot
    pf = pairs.f
    pti = pairs.ti
    ptj = pairs.tj
    gravity = setup.gravity
    drag = setup.drag
    dragged = drag.shape[0] != 0
    half = 0.5 * setup.dt
    for b in prange(bx.shape[0]):
        if bactive[b] == 0 or bfixed[b] != 0:
            continue
        fx = bm[b] * gravity[0]
        fy = bm[b] * gravity[1]
        fz = bm[b] * gravity[2]
        if dragged:
            c = drag[b]
            fx -= c * (bv[b, 0] + half * bf[b, 0] / bm[b])
            fy -= c * (bv[b, 1] + half * bf[b, 1] / bm[b])
            fz -= c * (bv[b, 2] + half * bf[b, 2] / bm[b])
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


@njit(cache=True, fastmath=FM)
def advance(nsteps, law, setup, bodies, spheres, pairs, walls, tethers):
    """Advance up to nsteps with the contact law `law` (ContactLaw.token); stop early when a
    sphere could move past skin/2 next step, or when a held sphere must give way.

    Returns (steps_done, max_overlap_ratio, n_lost_new, list_stale, give_way): list_stale says
    the displacement trigger fired, so the list must be rebuilt before the next step; give_way
    that the roller touches a held sphere or a moving one overlaps it by more than
    GIVE_WAY_OVERLAP (`Dem.give_way` releases it).
    """
    maxov = 0.0
    lost = 0
    for step in range(nsteps):
        t = setup.t0 + step * setup.dt
        disp, gone = _drift(setup, bodies, spheres)
        lost += gone
        ov, held_ov, touch = _contacts(law, t + setup.dt, setup, bodies, spheres, pairs, walls)
        maxov = max(maxov, ov)
        _pull_tethers(setup, spheres, tethers)
        _kick(setup, bodies, spheres, pairs)
        give = touch > 0 or held_ov > GIVE_WAY_OVERLAP
        if disp > 0.5 * setup.skin or give:
            return step + 1, maxov, lost, disp > 0.5 * setup.skin, give
    return nsteps, maxov, lost, False, False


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


