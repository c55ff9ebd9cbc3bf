"""Angle of repose of a heap (the test the contact parameters were calibrated on).

A ridge-shaped heap (periodic in y) is built by depositing the powder (the spreading
runs' bodies: a blend's fibres as clumps) with a triangular distribution of drop
positions onto a fixed particle base, then
released under gravity and cohesion until it stops.  The angle is fitted to
the top-surface profile of each flank between 20 % and 80 % of the heap height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from .case import SpreadCase
from .engine import Dem, Walls
from .factory import _deposit, deposit
from .law import DEFAULT_LAW, ContactLaw
from .params import PairScales, load_dem, pair_table, rayleigh_time_step, scaled_dem
from .powder import coarse_grain_scale, make_powder, species_psds


@dataclass
class ReposeResult:
    angle_deg: float
    left_deg: float
    right_deg: float
    height_m: float
    particles: int               # spheres in the heap (a clump's each)
    steps: int
    kinetic_energy_J: float
    angle_later_deg: float       # after a further `check_time_s`: a stable heap keeps its angle
    profile_x_m: np.ndarray
    profile_z_m: np.ndarray
    clumps: int = 0              # fibre clumps among the heap's bodies


def surface_angle(x, z, r, bin_m):
    """Heap angle (deg) from the top-surface profile z_top(x) = max(z + r) per bin.

    tan(theta) = 0.6 H / ((w20 - w80) / 2), with w20, w80 the profile widths at
    20 % and 80 % of the heap height H (above the lowest profile point): the mean
    flank slope, robust to the roughness of a small heap.  Returns
    (angle, left, right, H, x, z_top) where left/right use one flank each.
    """
    edges = np.arange(x.min(), x.max() + bin_m, bin_m)
    idx = np.digitize(x, edges) - 1
    top = np.full(len(edges), np.nan)
    np.fmax.at(top, idx, z + r)
    xc = edges + 0.5 * bin_m
    ok = np.isfinite(top)
    xc, top = xc[ok], top[ok]
    sm = np.convolve(np.r_[top[0], top, top[-1]], np.ones(3) / 3, mode="valid")
    peak = int(np.argmax(sm))
    h0 = sm.min()
    H = sm[peak] - h0

    def edge(level, side):
        """x where the smoothed profile last exceeds `level`, walking out from the peak."""
        rng_ = range(peak, len(sm)) if side > 0 else range(peak, -1, -1)
        last = peak
        for k in rng_:
            if sm[k] < level:
                # linear interpolation between bins last and k
                f = (sm[last] - level) / (sm[last] - sm[k])
                return xc[last] + f * (xc[k] - xc[last])
            last = k
        return xc[last]

    lo, hi = h0 + 0.2 * H, h0 + 0.8 * H
    out = []
    for side in (-1, 1):
        run = abs(edge(lo, side) - edge(hi, side))
        out.append(math.degrees(math.atan2(0.6 * H, run)) if run > 0 else 90.0)
    both = abs(edge(lo, 1) - edge(lo, -1)) - abs(edge(hi, 1) - edge(hi, -1))
    ang = math.degrees(math.atan2(0.6 * H, 0.5 * both)) if both > 0 else 90.0
    return ang, out[0], out[1], H, xc, top


def angle_of_repose(material: str = "peek", *, particles: int = 600, seed: int = 0,
                    width_m: float = 0.25e-3, half_base_m: float = 0.6e-3,
                    shear_modulus_Pa: float | None = 1e7, psd_truncation=(0.05, 0.99),
                    settle_time_s: float = 3e-3, base_thickness_m: float = 0.05e-3,
                    check_time_s: float = 0.5e-3, contact: ContactLaw = DEFAULT_LAW,
                    pair_scales: PairScales | None = None, fibre_coarse_grain: float = 1.0) -> ReposeResult:
    """Build, release and measure a heap of the material's powder: `particles` spheres of its
    first sphere species and the other species by mass fraction (a blend's fibres as the
    spreading runs' clumps, coarse-grained by fibre_coarse_grain), on a base of the first
    species' spheres; with the contact law and pair scales of a (calibrated) powder."""
    if particles < 50:
        raise InputError("particles", particles, "needs >= 50 for a measurable heap")
    dem = scaled_dem(load_dem(material, shear_modulus_Pa), pair_scales)
    s0 = next((k for k, s in enumerate(dem.species) if s.shape == "sphere"), None)
    if s0 is None:
        raise InputError("material", material, "has no sphere species for a heap")
    case = SpreadCase.build(material=str(material), particles=int(particles), seed=int(seed),
                            psd_truncation=tuple(psd_truncation), fibre_coarse_grain=fibre_coarse_grain,
                            shear_modulus_Pa=shear_modulus_Pa)
    par = pair_table(dem, coarse_grain_scale(dem, fibre_coarse_grain), contact)
    sp = dem.species[s0]
    psd = species_psds(case, dem)[s0]
    rng = np.random.default_rng(seed)
    L = 2.5 * half_base_m
    nb = int(1.6 * 0.35 * 2 * L * width_m * base_thickness_m / psd.mean_volume_m3())
    db = psd.sample(nb, rng)
    db = db[db < base_thickness_m]
    bpos = deposit([(np.zeros((1, 3)), np.array([0.5 * d])) for d in db], (-L, L), width_m, rng)
    keep = bpos[:, 2] + 0.5 * db <= base_thickness_m
    bpos, db = bpos[keep], db[keep]
    bodies = make_powder(case, dem, rng)
    nh = len(bodies)
    # triangular drop distribution -> a steep ridge that then relaxes to its angle
    rng2 = np.random.default_rng(seed + 1)
    tri = rng2.triangular(-half_base_m, 0.0, half_base_m, size=(nh, 1, 2))
    tri[:, :, 1] = rng2.uniform(0, width_m, (nh, 1))
    offs = np.concatenate([b[0] for b in bodies])
    hrad = np.concatenate([b[1] for b in bodies])
    start = np.r_[0, np.cumsum([len(b[1]) for b in bodies])].astype(np.int64)
    out = np.zeros((len(hrad), 3))
    _deposit((np.ascontiguousarray(bpos), np.ascontiguousarray(0.5 * db)),
             (np.ascontiguousarray(offs), np.ascontiguousarray(hrad), start), tri,
             (float(width_m), 0.0, np.zeros(3)), out, int(seed))
    out[:, 1] %= width_m
    allpos = np.concatenate([bpos, out])
    rad = np.concatenate([0.5 * db, hrad])
    rho = np.concatenate([np.full(len(db), sp.density_kg_m3)] + [np.full(len(b[1]), b[3]) for b in bodies])
    spec = np.concatenate([np.full(len(db), s0)] + [np.full(len(b[1]), b[2]) for b in bodies]).astype(np.int64)
    cid = np.concatenate([-np.ones(len(db), np.int64)]
                         + [np.full(len(b[1]), k if len(b[1]) > 1 else -1, np.int64) for k, b in enumerate(bodies)])
    fixed = np.r_[np.ones(len(db), bool), np.zeros(len(hrad), bool)]
    rmin = rad.min()
    rho_min = min(s.density_kg_m3 for s in dem.species)
    dt = 0.2 * rayleigh_time_step(rmin, rho_min, dem.shear_modulus_Pa, dem.poisson_ratio)
    eng = Dem(allpos, rad, rho, spec, par, width_m=width_m, time_step_s=dt, clump_id=cid, fixed=fixed,
              walls=Walls(substrate=True), law=contact, domain=(-2 * L, 2 * L, -1e-3, 0.05))
    mov = eng.bfixed[eng.sbody] == 0

    def measure():
        return surface_angle(eng.sx[mov, 0], eng.sx[mov, 2], eng.srad[mov],
                             bin_m=2.0 * psd.volume_quantile(0.5))

    eng.run(int(round(settle_time_s / dt)))
    ang, left, right, H, xc, top = measure()
    ke = eng.kinetic_energy()
    eng.run(int(round(check_time_s / dt)))
    later = measure()[0]
    return ReposeResult(ang, left, right, H, len(hrad), eng.steps, ke, later, xc, top,
                        clumps=sum(len(b[1]) > 1 for b in bodies))
