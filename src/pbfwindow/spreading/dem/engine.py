"""The DEM engine object: owns the arrays, neighbour lists, walls and the run loop.

`Dem.run(steps)` calls the compiled `kernels.advance` in chunks; a chunk ends when
a sphere has moved more than skin/2 since the last Verlet-list build, then the
list is rebuilt (contact history carried over) and the blow-up guard checks the
state.  Everything stays in numpy arrays; nothing loops per particle in Python.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np

from ...errors import InputError
from ...periodic import minimum_image, wrap
from . import kernels as K
from .law import ContactLaw, DEFAULT_LAW
from .neighbours import ListSpheres, neighbour_list

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass
class Walls:
    """Substrate plane z = 0 and the roller (cylinder along y, axis at x(t), z)."""

    substrate: bool = True
    roller: bool = False
    roller_x0_m: float = 0.0       # axis x at time t = 0 of the engine clock
    roller_z_m: float = 0.0        # axis height
    roller_radius_m: float = 2.5e-3
    speed_m_s: float = 0.0         # axis translation along +x
    omega_rad_s: float = 0.0       # angular velocity vector = (0, -omega, 0)


BASE, FROZEN = 1, 2     # bfixed values: held base particle, body frozen at rest (wakes)
#: the Verlet skin over the smallest radius, of every engine and scenario (0.5 by measurement,
#: docs/dem.md: fewer rebuilds for a few more pairs; the layer is the same as at 0.2)
SKIN_FRACTION = 0.5


class BlowUpError(InputError):
    """The run became unstable: too large a time step (or initial overlaps).  Says where: the
    roller axis x (None without a roller) and the engine time when the guard tripped, and
    the diameter of the run's largest sphere (how close two trips must be to be one place)."""

    def __init__(self, field: str, value, allowed: str, hint: str = "", *, roller_x_m=None,
                 time_s: float = float("nan"), diameter_m: float = float("nan")):
        super().__init__(field, value, allowed, hint)
        self.roller_x_m, self.time_s, self.diameter_m = roller_x_m, time_s, diameter_m

    def __reduce__(self):  # picklable with where it happened
        return (_blow_up, (self.field, self.value, self.allowed, self.hint,
                           self.roller_x_m, self.time_s, self.diameter_m))


def _blow_up(field, value, allowed, hint, roller_x_m, time_s, diameter_m):
    return BlowUpError(field, value, allowed, hint, roller_x_m=roller_x_m, time_s=time_s,
                       diameter_m=diameter_m)


def _chain_properties(pos, rad, mass):
    """Mass-scaled centre, principal inertia and axis of a chain of equal spheres.

    The union of overlapping spheres on a line is a solid of revolution; its
    profile r(x) = max_k sqrt(r^2 - (x - x_k)^2) is integrated numerically, so
    overlaps are not double counted.  Returns (com, Ip(3), axis(3), volume).
    """
    com = pos.mean(axis=0)
    r = rad[0]
    if len(rad) == 1:
        return com, np.full(3, 0.4 * mass * r * r), np.array([1.0, 0.0, 0.0]), 4 / 3 * np.pi * r**3
    axis = pos[-1] - pos[0]
    axis = axis / np.linalg.norm(axis)
    xs = (pos - com) @ axis
    x = np.linspace(xs.min() - r, xs.max() + r, 4001)
    prof2 = np.max(np.maximum(0.0, r * r - (x[:, None] - xs[None, :]) ** 2), axis=1)
    vol = np.trapezoid(np.pi * prof2, x)
    rho = mass / vol
    i_ax = rho * np.trapezoid(0.5 * np.pi * prof2**2, x)
    i_pp = rho * np.trapezoid(0.25 * np.pi * prof2**2 + np.pi * prof2 * x**2, x)
    return com, np.array([i_ax, i_pp, i_pp]), axis, vol


def _quat_from_x_axis(axis):
    """Unit quaternion rotating the body x axis onto `axis`."""
    ex = np.array([1.0, 0.0, 0.0])
    c = float(np.dot(ex, axis))
    if c < -1 + 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    v = np.cross(ex, axis)
    q = np.array([1.0 + c, v[0], v[1], v[2]])
    return q / np.linalg.norm(q)


class Dem:
    """A DEM system of spheres and rigid clumps with walls, ready to run."""

    def __init__(self, position_m, radius_m, density_kg_m3, species, par, *, width_m,
                 time_step_s, clump_id=None, fixed=None, velocity_m_s=None, walls=None,
                 skin_m=None, law: ContactLaw = DEFAULT_LAW, gravity=GRAVITY, domain=None,
                 max_speed_m_s=20.0, max_overlap_ratio=0.5, time_s=0.0, stock_key=None,
                 air_viscosity_Pa_s: float = 0.0):
        pos = np.asarray(position_m, float).reshape(-1, 3)
        n = len(pos)
        rad = np.asarray(radius_m, float)
        rho = np.broadcast_to(np.asarray(density_kg_m3, float), (n,))
        spec = np.asarray(species, np.int64)
        if not (width_m > 0):
            raise InputError("width_m", width_m, "must be > 0")
        if not (time_step_s > 0):
            raise InputError("time_step_s", time_step_s, "must be > 0")
        if np.any(~(rad > 0)):
            raise InputError("radius_m", float(rad.min()), "every radius must be > 0")
        if np.any(spec < 0) or np.any(spec >= par.shape[0] - 1):
            raise InputError("species", int(spec.max()), f"must index 0..{par.shape[0] - 2}")
        cid = -np.ones(n, np.int64) if clump_id is None else np.asarray(clump_id, np.int64)
        fix = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool)
        vel = np.zeros((n, 3)) if velocity_m_s is None else np.asarray(velocity_m_s, float)
        # group spheres into bodies (free spheres one each, clumps by id, contiguous) and
        # sort the bodies along a space-filling order of cells: neighbours sit close in
        # memory, which keeps the contact loop in cache
        bid = np.where(cid < 0, np.arange(n) + (cid.max() + 1 if n else 0), cid)
        order = _spatial_order(pos, rad, bid)
        key = np.where(cid < 0, -1 - np.arange(n), cid)[order]
        newbody = np.r_[True, key[1:] != key[:-1]]
        sbody = np.cumsum(newbody) - 1
        nb = int(sbody[-1]) + 1 if n else 0
        bs = np.r_[np.flatnonzero(newbody), n].astype(np.int64)
        self.order = order                       # engine sphere k = input sphere order[k]
        self.sx = pos[order].copy()
        self.srad = rad[order].copy()
        self.srho = rho[order].copy()
        self.sspec = spec[order].copy()
        self.scid = cid[order].copy()
        self.sbody = sbody.astype(np.int64)
        self.bs = bs
        smass = 4.0 / 3.0 * np.pi * self.srad**3 * self.srho
        self.bm = np.add.reduceat(smass, bs[:-1]) if n else np.zeros(0)
        self.bx = np.zeros((nb, 3))
        self.bv = np.zeros((nb, 3))
        self.bL = np.zeros((nb, 3))
        self.bq = np.tile([1.0, 0.0, 0.0, 0.0], (nb, 1))
        self.bIp = np.zeros((nb, 3))
        self.bfixed = np.zeros(nb, np.int8)
        self.bactive = np.ones(nb, np.int8)
        self.bisclump = (np.diff(bs) > 1).astype(np.int8)
        # bodies in stock (a finite key per sphere: the scenario's feed key) are out of the
        # run, like lost ones (inactive), until `feed` places them; inf: in the run
        self.bstock = np.full(nb, np.inf)
        if stock_key is not None:
            key = np.asarray(stock_key, float)[order]
            self.bstock[:] = np.minimum.reduceat(key, bs[:-1]) if n else np.zeros(0)
            self.bactive[np.isfinite(self.bstock)] = 0
        self.soff = np.zeros((n, 3))
        vs = vel[order]
        fs = fix[order]
        single = np.diff(bs) == 1
        ib = np.flatnonzero(single)
        s1 = bs[ib]
        # body volumes (a clump's: the union of its spheres, below): the air drag's diameter
        self.bvol = 4.0 / 3.0 * np.pi * self.srad[bs[:-1]] ** 3 if n else np.zeros(0)
        self.bx[ib] = self.sx[s1]
        self.bv[ib] = vs[s1]
        self.bIp[ib] = (0.4 * self.bm[ib] * self.srad[s1] ** 2)[:, None]
        self.bfixed[ib] = fs[s1]
        for b in np.flatnonzero(~single):   # clumps: a few per hundred spheres
            sl = slice(bs[b], bs[b + 1])
            p = self.sx[sl].copy()
            p[:, 1] = p[0, 1] + minimum_image(p[:, 1] - p[0, 1], width_m)
            com, Ip, axis, self.bvol[b] = _chain_properties(p, self.srad[sl], self.bm[b])
            q = _quat_from_x_axis(axis)
            self.bx[b] = com
            self.bq[b] = q
            self.bIp[b] = Ip
            self.soff[sl] = rotate(q * np.array([1, -1, -1, -1]), p - com)
            self.bv[b] = np.average(vs[sl], axis=0, weights=smass[sl])
            self.bfixed[b] = int(fs[sl].any())
        self.bx[:, 1] = wrap(self.bx[:, 1], width_m)
        self.bf = np.zeros((nb, 3))
        self.bt = np.zeros((nb, 3))
        self.sv = np.zeros((n, 3))
        self.sw = np.zeros((n, 3))
        self.svh = np.zeros((n, 3))
        self.swh = np.zeros((n, 3))
        self.sarm = np.zeros((n, 3))
        self.stk = np.zeros(n)                   # tethers (base spheres that gave way): stiffness,
        self.stc = np.zeros(n)                   # damping and anchor (give_way)
        self.sanchor = np.zeros((n, 3))
        self._set_inverse_mass()
        self.sf = np.zeros((n, 3))
        self.st = np.zeros((n, 3))
        if not isinstance(law, ContactLaw):
            raise InputError("law", law, "must be a ContactLaw")
        self.law = law
        self.par = np.ascontiguousarray(par, float)
        if self.par.shape[2:] != (len(law.columns),):
            raise InputError("par", f"shape {self.par.shape}", f"must have the law's {len(law.columns)} "
                             f"columns {law.columns} (params.pair_table)")
        self.whist = np.zeros((n, 2, law.history_size))
        self.width = float(width_m)
        self.dt = float(time_step_s)
        self.time_s = float(time_s)
        self.steps = 0
        self.gravity = np.asarray(gravity, float)
        self.walls = walls or Walls()
        rmin = float(self.srad.min()) if n else 1.0
        self.skin = float(skin_m) if skin_m is not None else SKIN_FRACTION * rmin
        self.extra = self.skin + law.pulloff_reach(self.par, float(self.srad.max()) if n else 1.0)
        self.domain = np.array(domain if domain is not None else (-1e3, 1e3, -1e3, 1e3), float)
        self.max_speed = float(max_speed_m_s)
        self.max_overlap_ratio = float(max_overlap_ratio)
        self.set_air_viscosity(air_viscosity_Pa_s)
        self.lost = 0
        self.released = 0        # held bodies released by give_way, and base bodies tethered
        self.tethered = 0
        self.rebuilds = 0
        self.sphere_steps = 0
        self._place_spheres()
        self.nstart = np.zeros(n + 1, np.int64)
        self.nj = np.zeros(0, np.int64)
        self.hist = np.zeros((0, law.history_size))
        self.rebuild()
        self._check_initial_overlap()

    # ------------------------------------------------------------------ helpers
    @property
    def n_spheres(self) -> int:
        return len(self.srad)

    @property
    def n_bodies(self) -> int:
        return len(self.bm)

    def _place_spheres(self):
        arm = rotate(self.bq[self.sbody], self.soff)
        self.sarm[:] = arm
        self.sx[:] = self.bx[self.sbody] + arm

    def rebuild(self):
        """Verlet list with skin; history of pairs still listed is kept."""
        (self.nstart, self.nj, self.hist, self.tstart, self.tslot) = neighbour_list(
            ListSpheres(self.sx, self.srad, self.sbody, self.bfixed, self.bactive), self.width,
            self.extra, (self.nstart, self.nj, self.hist))
        m = len(self.nj)
        self.pf = np.zeros((m, 3))
        self.pti = np.zeros((m, 3))
        self.ptj = np.zeros((m, 3))
        self.sx0 = self.sx.copy()
        self.rebuilds += 1

    def _overlaps(self):
        i = np.repeat(np.arange(self.n_spheres), np.diff(self.nstart))
        j = self.nj
        d = self.sx[i] - self.sx[j]
        d[:, 1] = minimum_image(d[:, 1], self.width)
        ov = self.srad[i] + self.srad[j] - np.linalg.norm(d, axis=1)
        return ov / np.minimum(self.srad[i], self.srad[j])

    def _check_initial_overlap(self):
        if len(self.nj):
            ov = self._overlaps()
            if ov.max() > 0.05:
                k = int(np.argmax(ov))
                raise InputError("initial overlap", f"{ov[k]:.3f} of the smaller radius",
                                 "initial overlaps must stay below 0.05 radius; "
                                 "place particles apart")

    def kinetic_energy(self) -> float:
        return float(K.kinetic_energy(self.bv, self.bL, self.bq, self.bm, self.bIp,
                                      self.bfixed, self.bactive, self.bisclump))

    def body_omega(self) -> np.ndarray:
        """World angular velocity of every body."""
        out = np.zeros_like(self.bL)
        for b in np.flatnonzero(self.bisclump):
            out[b] = K._omega_world(self.bq[b], self.bIp[b], self.bL[b])
        s = self.bisclump == 0
        out[s] = self.bL[s] / self.bIp[s, :1]
        return out

    def sphere_velocity(self) -> np.ndarray:
        """Full-step sphere velocities v + omega x arm (input order)."""
        w = self.body_omega()[self.sbody]
        v = self.bv[self.sbody] + np.cross(w, self.sarm)
        out = np.empty_like(v)
        out[self.order] = v
        return out

    def sphere_positions(self) -> np.ndarray:
        out = np.empty_like(self.sx)
        out[self.order] = self.sx
        return out

    def set_body_velocity(self, v=None, omega=None):
        """Set linear (N_b,3) and angular (N_b,3) velocities of the bodies."""
        if v is not None:
            self.bv[:] = v
        if omega is not None:
            om = np.broadcast_to(np.asarray(omega, float), self.bL.shape)
            for b in range(self.n_bodies):
                if self.bisclump[b]:
                    # L = R I R^T omega
                    q = self.bq[b]
                    qc = q * np.array([1, -1, -1, -1])
                    wb = rotate(qc, om[b])
                    self.bL[b] = rotate(q, wb * self.bIp[b])
                else:
                    self.bL[b] = om[b] * self.bIp[b, 0]

    # ------------------------------------------------------------------ freezing
    def body_speed(self) -> np.ndarray:
        """Largest sphere-centre speed of each body (spin of a sphere about its own
        centre moves nothing, so it does not count)."""
        v = self.bv[self.sbody] + np.cross(self.body_omega()[self.sbody], self.sarm)
        return np.maximum.reduceat(np.sqrt((v * v).sum(axis=1)), self.bs[:-1]) \
            if self.n_spheres else np.zeros(0)

    def freeze(self, bodies: np.ndarray) -> int:
        """Hold the given free bodies like the base: no integration, and their pairs with
        other held spheres leave the neighbour list.  Returns how many were frozen."""
        b = np.flatnonzero(np.asarray(bodies, bool) & (self.bfixed == 0) & (self.bactive != 0))
        if len(b) == 0:
            return 0
        self.bfixed[b] = FROZEN
        self.bv[b] = 0.0
        self.bL[b] = 0.0
        self.bf[b] = 0.0
        self.bt[b] = 0.0
        self._set_inverse_mass()
        self.rebuild()
        return len(b)

    def wake(self, wake_speed_m_s: float) -> int:
        """Release every frozen body that a free body faster than wake_speed_m_s can
        touch (a list partner: within r_i + r_j + skin + pull-off)."""
        if not np.any(self.bfixed == FROZEN) or len(self.nj) == 0:
            return 0
        i = np.repeat(np.arange(self.n_spheres), np.diff(self.nstart))
        bi, bj = self.sbody[i], self.sbody[self.nj]
        fast = (self.bfixed == 0) & (self.bactive != 0) & (self.body_speed() > wake_speed_m_s)
        hit = np.zeros(self.n_bodies, bool)
        hit[bi[fast[bj]]] = True
        hit[bj[fast[bi]]] = True
        hit &= self.bfixed == FROZEN
        if not hit.any():
            return 0
        self.bfixed[hit] = 0
        self._set_inverse_mass()
        self.rebuild()
        return int(hit.sum())

    def give_way(self) -> tuple[int, int]:
        """Release the held bodies that must give way (`kernels.advance` stopped for them).  One
        the roller touches is released: a frozen body wakes, a base body becomes powder (the
        roller sweeps what stands in its way).  One that a moving sphere overlaps by more than
        kernels.GIVE_WAY_OVERLAP of the smaller radius yields: a frozen body wakes, a base body
        moves from then on, tethered to where it stood (`_tether`).  Returns (released,
        tethered)."""
        held = self.bfixed[self.sbody] != 0
        act = self.bactive[self.sbody] != 0
        touched = np.zeros(self.n_spheres, bool)
        over = np.zeros(self.n_spheres, bool)
        w = self.walls
        if w.roller:
            ex = self.sx[:, 0] - (w.roller_x0_m + w.speed_m_s * self.time_s)
            ez = self.sx[:, 2] - w.roller_z_m
            touched = held & act & (np.hypot(ex, ez) < (w.roller_radius_m + self.srad) * (1 + 1e-12))
        if len(self.nj):
            i = np.repeat(np.arange(self.n_spheres), np.diff(self.nstart))
            j = self.nj
            # the kernel's test, a hair lower (numpy and the compiled kernel round differently)
            k = (self._overlaps() > K.GIVE_WAY_OVERLAP * (1 - 1e-9)) & (held[i] != held[j]) & act[i] & act[j]
            over[i[k & held[i]]] = True
            over[j[k & held[j]]] = True
        released = np.unique(self.sbody[touched | over])
        if len(released) == 0:
            return 0, 0
        tethered = np.setdiff1d(np.unique(self.sbody[over]), self.sbody[touched])
        tethered = tethered[self.bfixed[tethered] == BASE]
        self._tether(tethered)
        self.bfixed[released] = 0
        self._set_inverse_mass()
        self.rebuild()
        self.released += len(released) - len(tethered)
        self.tethered += len(tethered)
        return len(released) - len(tethered), len(tethered)

    def _tether(self, bodies: np.ndarray) -> None:
        """Let held bodies move, each sphere pulled back to where it stands by a spring-dashpot:
        the stiffness of a contact of two such spheres at GIVE_WAY_OVERLAP of their radius
        (the law's normal stiffness there), critically damped for the body's translation.  The
        base stands for the powder below the layer, which yields where it is overloaded and
        springs back; a tethered sphere stays base (`base_bodies`)."""
        b = np.asarray(bodies, np.int64)
        s = np.flatnonzero(np.isin(self.sbody, b))
        r = self.srad[s]
        k = np.array([self.law.normal_stiffness(self.par[q, q], K.GIVE_WAY_OVERLAP * x, 0.5 * x)
                      for q, x in zip(self.sspec[s], r)])
        per = self.bm[self.sbody[s]] / np.diff(self.bs)[self.sbody[s]]     # body mass per sphere
        self.stk[s] = k
        self.stc[s] = 2.0 * np.sqrt(k * per)
        self.sanchor[s] = self.sx[s]

    def base_bodies(self) -> np.ndarray:
        """The bodies of the base: held (BASE) or moving on a tether."""
        tethered = np.zeros(self.n_bodies, bool)
        tethered[self.sbody[self.stk > 0.0]] = True
        return (self.bfixed == BASE) | tethered

    def stocked(self, upto: float) -> np.ndarray:
        """Bodies in stock whose feed key is below `upto`, in key order."""
        b = np.flatnonzero(self.bstock < upto)
        return b[np.argsort(self.bstock[b], kind="stable")]

    def feed(self, bodies: np.ndarray, centre_m: np.ndarray, velocity_m_s) -> int:
        """Bring stocked bodies into the run at body centres `centre_m` (n, 3), with
        `velocity_m_s` (3,) and no spin; their orientation is the one they were made with.
        The caller places them clear of the others (factory.deposit).  Returns how many."""
        b = np.asarray(bodies, np.int64)
        if len(b) == 0:
            return 0
        if not np.all(np.isfinite(self.bstock[b])):
            raise ValueError("only bodies in stock can be fed")
        self.bx[b] = centre_m
        self.bx[b, 1] = wrap(self.bx[b, 1], self.width)
        self.bv[b] = velocity_m_s
        self.bL[b] = 0.0
        self.bf[b] = 0.0
        self.bt[b] = 0.0
        self.bstock[b] = np.inf
        self.bactive[b] = 1
        s = np.flatnonzero(np.isin(self.sbody, b))
        self.sx[s] = self.bx[self.sbody[s]] + self.sarm[s]
        self.whist[s] = 0.0
        self.rebuild()
        return len(b)

    def set_air_viscosity(self, viscosity_Pa_s: float) -> None:
        """Stokes drag of still air on every free body from now on: F = -3 pi mu d v, d the body's
        volume-equivalent diameter (0: no drag, the kernels' default path).  Stokes holds for
        particle Reynolds numbers below ~1 (a 47 um PEEK sphere at its terminal 0.09 m/s in air:
        0.27); no rotational drag."""
        mu = float(viscosity_Pa_s)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise InputError("air_viscosity_Pa_s", viscosity_Pa_s, "must be a finite number >= 0")
        self.air_viscosity = mu
        d = np.cbrt(6.0 / np.pi * self.bvol)
        self.drag = 3.0 * np.pi * mu * d if mu > 0.0 else np.zeros(0)

    def _set_inverse_mass(self):
        held = self.bfixed[self.sbody] != 0
        smass = 4.0 / 3.0 * np.pi * self.srad**3 * self.srho
        self.sinvm = np.where(held, 0.0, 1.0 / self.bm[self.sbody])
        self.sinvI = np.where(held, 0.0, 1.0 / (0.4 * smass * self.srad**2))

    # ------------------------------------------------------------------ running
    parallel_min_spheres = 1500  # moving spheres; below this, thread start-up costs more than it saves

    def run(self, steps: int, callback=None):
        """Advance `steps` time steps (callback(self) after each chunk)."""
        nt = numba.get_num_threads()
        if np.count_nonzero(self.bfixed[self.sbody] == 0) < self.parallel_min_spheres:
            numba.set_num_threads(1)
        try:
            self._run(int(steps), callback)
        finally:
            numba.set_num_threads(nt)

    def _run(self, steps, callback):
        left = steps
        w = self.walls
        while left > 0:
            done, ov, lost, stale, give = K.advance(
                left, self.law.token,
                K.Setup(self.dt, self.time_s, self.gravity, self.width, self.skin, self.domain, self.par,
                        self.drag),
                K.Bodies(self.bx, self.bv, self.bL, self.bq, self.bm, self.bIp, self.bf, self.bt,
                         self.bfixed, self.bactive, self.bs, self.bisclump),
                K.Spheres(self.sx, self.sv, self.sw, self.svh, self.swh, self.srad, self.sspec,
                          self.sbody, self.soff, self.sarm, self.sinvm, self.sinvI, self.sf,
                          self.st, self.sx0),
                K.Pairs(self.nstart, self.nj, self.hist, self.tstart, self.tslot, self.pf,
                        self.pti, self.ptj),
                K.WallState(self.whist, bool(w.substrate), bool(w.roller), float(w.roller_x0_m),
                            float(w.roller_z_m), float(w.roller_radius_m), float(w.speed_m_s),
                            float(w.omega_rad_s)),
                K.Tethers(np.flatnonzero(self.stk), self.stk, self.stc, self.sanchor))
            left -= done
            self.steps += done
            self.time_s += done * self.dt
            self.sphere_steps += done * int(np.count_nonzero(
                (self.bactive[self.sbody] != 0) & (self.bfixed[self.sbody] == 0)))
            self.lost += lost
            self._guard(ov)
            rebuilt = give and any(self.give_way())     # at once, before the overlap grows
            if stale and not rebuilt:   # whatever the chunk: run(1) repeated must stay safe
                self.rebuild()
            if callback is not None:
                callback(self)

    def _guard(self, overlap_ratio):
        dt = self.dt
        reason = None
        if not (K.all_finite(self.bx) and K.all_finite(self.bv)):
            reason = "NaN or infinite positions/velocities"
        elif overlap_ratio > self.max_overlap_ratio:
            reason = (f"overlap {overlap_ratio:.2f} of a radius exceeds "
                      f"{self.max_overlap_ratio}")
        else:
            act = (self.bactive != 0) & (self.bfixed == 0)
            vmax = float(np.sqrt((self.bv[act] ** 2).sum(axis=1)).max()) if act.any() else 0.0
            if vmax > self.max_speed:
                reason = f"speed {vmax:.3g} m/s exceeds {self.max_speed:.3g} m/s (kinetic energy explosion)"
        if reason:
            w = self.walls
            x = w.roller_x0_m + w.speed_m_s * self.time_s if w.roller else None
            where = f", roller axis at x = {x * 1e3:.4g} mm" if x is not None else ""
            raise BlowUpError("time_step_s", dt,
                              f"the run became unstable at t = {self.time_s:.4g} s{where}: {reason}",
                              hint=f"try time_step_s <= {dt / 4:.3g}", roller_x_m=x, time_s=self.time_s,
                              diameter_m=2.0 * float(self.srad.max()) if self.n_spheres else 0.0)

    # ------------------------------------------------------------------ restart
    _SAVE = ("order", "sx", "srad", "srho", "sspec", "scid", "sbody", "bs", "bm", "bx", "bv",
             "bL", "bq", "bIp", "bfixed", "bactive", "bstock", "bisclump", "soff", "bf", "bt", "sv", "sw", "svh", "swh",
             "sarm", "sinvm", "sinvI", "sf", "st", "whist", "par", "nstart", "nj", "hist",
             "tstart", "tslot", "sx0", "domain", "gravity", "bvol", "drag", "stk", "stc", "sanchor")

    #: the engine's scalars, stored as named 0-d arrays (name -> type)
    _SCALARS = {"width": float, "dt": float, "time_s": float, "steps": int, "skin": float,
                "extra": float, "max_speed": float, "air_viscosity": float,
                "max_overlap_ratio": float, "lost": int, "sphere_steps": int, "rebuilds": int,
                "released": int, "tethered": int}

    def state_arrays(self) -> dict:
        """Everything needed to continue the run bit for bit, as named numpy arrays."""
        d = {k: getattr(self, k) for k in self._SAVE}
        d.update({k: np.array(getattr(self, k)) for k in self._SCALARS})
        d["law"] = np.array(self.law.model_dump_json())
        d.update({f"wall_{f.name}": np.array(getattr(self.walls, f.name))
                  for f in dataclasses.fields(Walls)})
        return d

    @classmethod
    def from_arrays(cls, d: dict) -> "Dem":
        self = cls.__new__(cls)
        for k in cls._SAVE:
            if k == "bstock" and k not in d:          # a checkpoint from before the stock
                self.bstock = np.full(len(d["bm"]), np.inf)
                continue
            if k in ("bvol", "drag") and k not in d:  # ... from before the air drag: none, and
                # the volumes summed over each body's spheres (a clump's overlaps counted twice)
                self.drag = np.zeros(0)
                self.bvol = np.add.reduceat(4.0 / 3.0 * np.pi * np.asarray(d["srad"]) ** 3, np.asarray(d["bs"])[:-1])
                continue
            if k in ("stk", "stc", "sanchor") and k not in d:     # ... from before the tethers
                setattr(self, k, np.zeros((len(d["srad"]), 3) if k == "sanchor" else len(d["srad"])))
                continue
            setattr(self, k, np.array(d[k]))
        #: scalars a checkpoint from before them lacks, and their value then
        before = {"air_viscosity": 0.0, "released": 0, "tethered": 0}
        for k, typ in cls._SCALARS.items():
            setattr(self, k, typ(d[k]) if k in d or k not in before else before[k])
        self.law = ContactLaw.model_validate_json(str(d["law"]))
        self.walls = Walls(**{f.name: type(f.default)(d[f"wall_{f.name}"])
                              for f in dataclasses.fields(Walls)})
        m = len(self.nj)
        self.pf = np.zeros((m, 3))
        self.pti = np.zeros((m, 3))
        self.ptj = np.zeros((m, 3))
        return self


def _spatial_order(pos, rad, bid):
    """Sphere order: bodies sorted by the (x, z) cell of their mean position.

    y is left out so that a shift across the periodic boundary keeps the order
    (and hence the floating-point summation order) unchanged.
    """
    n = len(pos)
    if n == 0:
        return np.zeros(0, np.int64)
    ub, inv = np.unique(bid, return_inverse=True)
    cnt = np.bincount(inv)
    centre = np.stack([np.bincount(inv, pos[:, k]) / cnt for k in range(3)], axis=1)
    c = 2.0 * float(rad.max())
    cell = np.floor((centre - centre.min(axis=0)) / c).astype(np.int64)
    body_rank = np.lexsort((np.arange(len(ub)), cell[:, 2], cell[:, 0]))
    rank = np.empty(len(ub), np.int64)
    rank[body_rank] = np.arange(len(ub))
    return np.lexsort((np.arange(n), rank[inv]))


def rotate(q, v):
    """Rotate v (..., 3) by unit quaternion(s) q (..., 4), scalar first (broadcasting)."""
    q = np.asarray(q, float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)
