"""The spreading scenario's set-up: the bed, the base, the pile and the engine, checked and
bounded before anything is allocated.

Geometry (shared with the LAMMPS backend and the layer analysis): substrate at
z = 0; fixed base particles in 0 <= z <= base_top_m (base = "particles", the
default: every layer but the first is spread onto powder, METHOD 2.1), or the
smooth substrate (base = "wall", base_top_m = 0); roller lowest point at
z = base_top_m + layer_thickness_m, axis along y, starting at x = 0 and moving
along +x at speed_m_s with angular velocity (0, -omega, 0) (counter-rotation);
bed x in [0, bed_length_m], y in [0, bed_width_m) periodic; the pile is
deposited in front (+x) of the roller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ...limits import check as check_bound
from ...particles import ParticleState
from .case import SpreadCase, verlet_skin_m
from .cost import SpreadCost, base_spheres, check_spread_cost, pile_spheres
from .engine import FROZEN, Dem, Walls
from .factory import deposit
from .params import DemMaterial, load_dem, pair_table, rayleigh_time_step, scaled_dem
from .pile import SOLID_FRACTION_GUESS, heap_box_length, feed_keys, heap_height
from .powder import sphere_radii, coarse_grain_scale, make_powder, species_psds

PRIOR_CLUMP_ID0 = 10**9         # clump ids of the previous layers start here


def phase_steps(case: SpreadCase, dt: float) -> tuple[int, int, int]:
    """(settle, spread, final settle) step counts at time step dt, refused beyond the
    dem_steps bound (pbfwindow.limits) before anything is allocated for them."""
    n = (case.settle_time_s / dt, max(1.0, case.travel_m / case.speed_m_s / dt), case.final_settle_time_s / dt)
    total = sum(n) if not case.max_steps else min(sum(n), case.max_steps)
    check_bound("dem_steps", total, "time step (s)", dt,
                f"{case.travel_m:g} m at {case.speed_m_s:g} m/s plus the settling")
    return int(round(n[0])), max(1, int(round(n[1]))), int(round(n[2]))


def check_width(case: SpreadCase, dem: DemMaterial, psds) -> None:
    """The periodic width must exceed the largest sphere with its neighbour skin, so that no
    sphere reaches its own periodic image."""
    rmin, rmax = sphere_radii(case, dem, psds)
    need = 2.0 * rmax + verlet_skin_m(case, rmin)
    if not case.bed_width_m > need:
        raise InputError("bed_width_m", case.bed_width_m,
                         f"must exceed {need:.3g} m: the periodic width must be wider than the largest "
                         f"sphere (diameter {2 * rmax:.3g} m) with its neighbour skin")


def check_thickness(case: SpreadCase, dem: DemMaterial, psds) -> None:
    """The layer must be thicker than the smallest particle the powder's size distributions allow
    (the one range of every entry point, schema.LayerThickness, is the other half of the rule)."""
    d_min = 2.0 * sphere_radii(case, dem, psds)[0]
    if not case.layer_thickness_m > d_min:
        raise InputError("layer_thickness_m", case.layer_thickness_m,
                         f"must exceed the smallest particle diameter of {case.material}, {d_min * 1e3:.4g} mm "
                         f"({d_min:.3g} m)")


def check_cost(case: SpreadCase) -> SpreadCase:
    """Refuse a case that cannot run (its layer thinner than the smallest particle, a periodic
    width too narrow) or whose run would exceed its bounds, steps alone (dem_steps) or as a whole
    (spheres, sphere-steps, memory: spread_cost), before any particle is made."""
    check_spread_cost(spread_cost(case))
    return case


def spread_cost(case: SpreadCase) -> SpreadCost:
    """The run's size, estimated from the case (pbfwindow.spreading.dem.cost).  The time step
    is bounded from below by the Rayleigh time of the smallest sphere the powder's size
    distributions allow (the run itself uses the smallest one it drew)."""
    dem = load_dem(case.material, case.shear_modulus_Pa)
    psds = species_psds(case, dem)
    check_thickness(case, dem, psds)
    check_width(case, dem, psds)
    dt = planned_time_step(case, dem, psds)
    steps = sum(phase_steps(case, dt))
    pile, solid_m3 = pile_spheres(case, dem, psds)
    heap = heap_box_length(solid_m3 / SOLID_FRACTION_GUESS, case.bed_width_m, case.roller_radius_m,
                           case.layer_thickness_m, heap_height(case))
    return SpreadCost(pile, base_spheres(case, dem, psds, heap), min(steps, case.max_steps or steps), dt, case.layers)


def planned_time_step(case: SpreadCase, dem: DemMaterial | None = None, psds=None) -> float:
    """The time step a run is planned with: the case's, else the safety factor x the Rayleigh
    time of the smallest sphere the size distributions allow (a run uses the smallest it drew,
    so it takes at most as many steps as planned)."""
    if case.time_step_s is not None:
        return case.time_step_s
    dem = dem or load_dem(case.material, case.shear_modulus_Pa)
    psds = psds or species_psds(case, dem)
    rho_min = min(s.density_kg_m3 for s in dem.species)
    return case.time_step_safety * rayleigh_time_step(sphere_radii(case, dem, psds)[0], rho_min,
                                                      dem.shear_modulus_Pa, dem.poisson_ratio)


@dataclass
class Setup:
    case: SpreadCase
    dem: DemMaterial
    par: np.ndarray
    dt: float
    rayleigh_s: float
    base_top: float
    roller_z: float
    pile_length: float
    engine: Dem


def build_setup(case: SpreadCase, progress: bool = False, prior: ParticleState | None = None,
                layer_index: int = 1) -> Setup:
    """Factory: base (fixed particles or wall) and deposited pile, engine ready to settle.

    With `prior` (the bed after pass layer_index - 1), the previous layers replace the
    generated base: held as frozen bodies (a fast neighbour wakes them), powder pushed
    past the roller's travel is gone to the overflow, the platform has dropped by
    (layer_index - 1) t, and the fresh dose is deposited on top.
    """
    if prior is None:
        check_cost(case)        # the run as a whole, before anything is made
    dem = scaled_dem(load_dem(case.material, case.shear_modulus_Pa), case.pair_scales)
    par = pair_table(dem, coarse_grain_scale(dem, case.fibre_coarse_grain), case.contact)
    # pass 1 draws from the case's seed (a one-layer run is the first pass); later passes
    # draw fresh powder from (seed, pass)
    rng = np.random.default_rng(case.seed if layer_index == 1 else [case.seed, layer_index])
    W, L, R = case.bed_width_m, case.bed_length_m, case.roller_radius_m
    psds = species_psds(case, dem)
    check_thickness(case, dem, psds)
    check_width(case, dem, psds)
    bodies = make_powder(case, dem, rng)
    # --- time step from the smallest sphere (Rayleigh) ---
    rmin = min(float(b[1].min()) for b in bodies)
    rho_min = min(dem.species[b[2]].density_kg_m3 for b in bodies)
    base_psd = None
    if case.base == "particles":
        k0 = next(k for k, s in enumerate(dem.species) if s.shape == "sphere") \
            if any(s.shape == "sphere" for s in dem.species) else 0
        base_psd = (k0, psds[k0])
        rmin = min(rmin, 0.5 * psds[k0].d_min_m)
    dt_r = rayleigh_time_step(rmin, rho_min, dem.shear_modulus_Pa, dem.poisson_ratio)
    if case.time_step_s is not None:
        if case.time_step_s > dt_r:
            raise InputError("time_step_s", case.time_step_s,
                             f"must not exceed the Rayleigh limit {dt_r:.3g} s of the smallest "
                             f"sphere (r = {rmin:.3g} m); {case.time_step_safety} x that is the default")
        dt = case.time_step_s
    else:
        dt = case.time_step_safety * dt_r
    phase_steps(case, dt)   # the step count is bounded before the factory allocates anything
    # --- base ---
    pos_l, rad_l, rho_l, spec_l, cid_l, fix_l = [], [], [], [], [], []
    base_top = 0.0
    h = case.base_thickness_m
    due = feed_keys(case, bodies)
    stock = [(b, k) for b, k in zip(bodies, due) if np.isfinite(k)]
    bodies = [b for b, k in zip(bodies, due) if not np.isfinite(k)]
    pile_h = heap_height(case)

    def heap_box(heap) -> float:
        """Length of the deposition box of a heap of these bodies."""
        solid = sum(len(b[1]) * 4 / 3 * np.pi * b[1][0] ** 3 * b[3] / dem.species[b[2]].density_kg_m3
                    for b in heap)
        return heap_box_length(solid / SOLID_FRACTION_GUESS, W, R, case.layer_thickness_m, pile_h)

    pile_len = heap_box(bodies)
    # the base reaches past the travel's end far enough for a heap of all the powder
    all_len = heap_box(bodies + [b for b, _ in stock]) if stock else pile_len
    x_base = (-0.5e-3, L + all_len + 0.5e-3)
    n_prior_base = 0
    if prior is not None:
        keep = (prior.position_m[:, 0] < case.travel_m) | prior.fixed   # past it: overflow
        fixed_base = prior.fixed[keep]
        order = np.argsort(~fixed_base, kind="stable")       # the original base first
        n_prior_base = int(fixed_base.sum())
        pos_l.append(prior.position_m[keep][order])
        rad_l.append(prior.radius_m[keep][order])
        rho_l.append(prior.density_kg_m3[keep][order])
        spec_l.append(prior.species[keep][order])
        cid = prior.clump_id[keep][order]                    # clumps stay clumps: renumbered
        _, inv = np.unique(cid, return_inverse=True)         # apart from the new pile's ids
        cid_l.append(np.where(cid >= 0, PRIOR_CLUMP_ID0 + inv.reshape(-1), -1).astype(np.int64))
        fix_l.append(np.ones(int(keep.sum()), bool))
        base_top = prior.base_top_m + case.layer_thickness_m
    elif case.base == "particles":
        k0, psd0 = base_psd
        if h <= psd0.d_min_m:
            raise InputError("base_thickness_m", h, f"must exceed the smallest diameter {psd0.d_min_m:.3g} m")
        nbase_est = 1.6 * 0.35 * (x_base[1] - x_base[0]) * W * h / psd0.mean_volume_m3()
        check_bound("particles", nbase_est, "particle base", f"{nbase_est:.3g} particles",
                    "bed_length_m x bed_width_m x base_thickness_m")
        nbase = int(nbase_est) + 1
        d = psd0.sample(nbase, rng)
        d = d[d < h]
        bpos = deposit([(np.zeros((1, 3)), np.array([0.5 * x])) for x in d], x_base, W, rng,
                       candidates=8)
        keep = np.isfinite(bpos[:, 0]) & (bpos[:, 2] + 0.5 * d <= h)
        bpos, d = bpos[keep], d[keep]
        base_top = h
        pos_l.append(bpos)
        rad_l.append(0.5 * d)
        rho_l.append(np.full(len(d), dem.species[k0].density_kg_m3))
        spec_l.append(np.full(len(d), k0))
        cid_l.append(-np.ones(len(d), np.int64))
        fix_l.append(np.ones(len(d), bool))
    roller_z = base_top + case.layer_thickness_m + R
    # --- pile ---
    ppos = deposit([(b[0], b[1]) for b in bodies], (0.0, pile_len), W, rng,
                   existing_pos=np.concatenate(pos_l) if pos_l else None,
                   existing_rad=np.concatenate(rad_l) if rad_l else None,
                   candidates=6, roller=(R, 0.0, roller_z))
    sstart = np.cumsum([0] + [len(b[1]) for b in bodies])
    for attempt in range(6):       # bodies that found no place: a longer box, same rng stream
        bad = [i for i in range(len(bodies)) if not np.isfinite(ppos[sstart[i]:sstart[i + 1], 0]).all()]
        if not bad:
            break
        good = np.isfinite(ppos[:, 0])
        ex = np.concatenate(pos_l + [ppos[good]]) if pos_l else ppos[good]
        er = np.concatenate(rad_l + [np.concatenate([b[1] for b in bodies])[good]])
        pile_len *= 1.5
        redo = deposit([(bodies[i][0], bodies[i][1]) for i in bad], (0.0, pile_len), W, rng,
                       existing_pos=ex, existing_rad=er, candidates=6, roller=(R, 0.0, roller_z))
        k = 0
        for i in bad:
            n = sstart[i + 1] - sstart[i]
            ppos[sstart[i]:sstart[i + 1]] = redo[k:k + n]
            k += n
    key_l = [np.full(len(p), np.inf) for p in pos_l]     # base / previous layers: in the run
    cid = 0

    def add_powder(p, b, key=np.inf):
        """One powder body at sphere positions p into the engine's lists; a clump gets the
        next clump id; a finite key puts it in stock."""
        nonlocal cid
        n = len(b[1])
        pos_l.append(p)
        rad_l.append(b[1])
        rho_l.append(np.full(n, b[3]))
        spec_l.append(np.full(n, b[2]))
        if n > 1:
            cid_l.append(np.full(n, cid, np.int64))
            cid += 1
        else:
            cid_l.append(-np.ones(1, np.int64))
        fix_l.append(np.zeros(n, bool))
        key_l.append(np.full(n, key))

    nlost = 0
    s = 0
    for b in bodies:
        n = len(b[1])
        p = ppos[s:s + n]
        s += n
        if not np.isfinite(p[:, 0]).all():
            nlost += 1
            continue
        add_powder(p, b)
    if nlost:
        raise InputError("particles", case.particles,
                         f"{nlost} bodies found no place in the pile box of {pile_len:.3g} m")
    # the stock (steady pile): out of the run until poured; parked above the bed where it will
    # be poured, so that the engine's memory order puts it next to the powder it will join
    for b, k in stock:
        add_powder(np.array([k, rng.uniform(0.0, W), roller_z + R + 1e-3]) + b[0], b, k)
    walls = Walls(substrate=True, roller=True, roller_x0_m=0.0, roller_z_m=roller_z,
                  roller_radius_m=R, speed_m_s=0.0, omega_rad_s=0.0)
    vmax = 20.0 * (case.speed_m_s + case.omega_rad_s * R) + 1.0
    domain = (-R - 2e-3, L + all_len + R + 5e-3, -1e-3, 0.05)
    eng = Dem(np.concatenate(pos_l), np.concatenate(rad_l), np.concatenate(rho_l),
              np.concatenate(spec_l), par, width_m=W, time_step_s=dt,
              clump_id=np.concatenate(cid_l), fixed=np.concatenate(fix_l), walls=walls,
              skin_m=verlet_skin_m(case, rmin),
              law=case.contact,
              domain=domain, max_speed_m_s=vmax, stock_key=np.concatenate(key_l))
    if prior is not None:        # previous layers: powder at rest, held until something wakes it
        n_prior = len(pos_l[0])
        in_prior = np.zeros(eng.n_spheres, bool)
        in_prior[np.argsort(eng.order)[n_prior_base:n_prior]] = True
        eng.bfixed[np.unique(eng.sbody[in_prior])] = FROZEN
    return Setup(case, dem, par, dt, dt_r, base_top, roller_z, pile_len, eng)

