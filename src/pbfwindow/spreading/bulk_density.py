"""Poured bulk density of the simulated powder (in the manner of ISO 60 / ASTM D7481); the
cup that `tap_density` taps.

The same particles as the spreading runs (same PSD and truncation, same DEM species,
contact law, pair parameters, shear modulus, fibre coarse-graining and time-step rule,
built by the spreading factory `make_powder`) are poured into a cup, left to settle
and measured:

* **Cup.** Bottom: the substrate plane z = 0.  y: periodic (width `cup_width_m`), so
  there is no wall across y.  x: two flat walls at x = 0 and x = cup_length_m, each a
  square lattice of fixed spheres (radius r_w, spacing r_w: neighbours overlap, the
  lattice holes are closed, the surface undulates by 0.29 r_w) that interact with the
  powder through the METHOD's *wall* parameters (glass: no adhesion, mu = 0.1429), as
  the substrate does.  The engine has no plane side walls, hence the lattice.
* **Pour.** The bodies are scattered overlap-free, in random order, over a column above
  the cup bottom at solid fraction `rain_solid_fraction`, each body clear of the walls, and
  each is given the downward speed of its fall from the funnel outlet through still air
  (`drop_height_m`, ISO 60: 20-30 mm above the cup; `stokes_fall`): with Stokes drag
  F = -3 pi mu d v (`air_viscosity_Pa_s`, room-temperature air 1.8e-5 Pa s; d the body's
  volume-equivalent diameter) a body approaches its terminal velocity rho d^2 g / (18 mu)
  within ~v_t^2 / g of fall: 0.087 m/s for a 47 um PEEK sphere, 0.28 m/s for an 85 um one,
  a few mm/s for the fines, instead of the drag-free sqrt(2 g h) = 0.70 m/s of a 25 mm fall
  (~65x the impact energy of the D50 sphere).  The drag acts in the cup too, so the rain
  keeps those speeds as it falls onto the growing bed; the rain is dense (0.25) so that it
  starts close above the bed and the slow fines land within milliseconds.  With
  `air_viscosity_Pa_s = 0` every body falls drag-free and arrives at sqrt(2 g h): the pour
  of issue 12, whose rain was sparse (`DRAG_FREE_POUR`: 0.12).  Stokes drag holds for
  particle Reynolds numbers below ~1 (0.27 for the D50 sphere at its terminal velocity,
  1.6 for the D90 one, where it underestimates the drag by ~20 %).  What it leaves out: a
  real funnel's stream falls as a jet, in which the air moves with the powder; the rain
  here is the limit of a powder that reaches the cup particle by particle (a sieve, a
  Scott volumeter, or the gentle fill of ISO 3953).
* **Settle.** Gravity and cohesion act, at least `min_settle_time_s` after the last body
  landed, until the packing in the measuring box changes by less than
  `packing_tolerance` between two checks `check_interval_s` apart and the median body
  speed is below `settle_speed_m_s`.  (A kinetic-energy threshold does not work here: a
  few bodies at the top surface keep rattling at ~0.1 m/s for milliseconds and carry
  most of the kinetic energy, while the bulk below has come to rest.)
* **Measure (strike-off).** The bulk density is the mass inside a measuring box divided
  by its volume: x at least `wall_margin_d90` D90 away from either wall (no wall
  effect), the whole periodic width in y, z from `bottom_margin_d90` D90 above the
  bottom (no ordered wall layer) up to the strike-off height `top_margin_d90` D90 below
  the 5th percentile of the top surface over the box (every column is full up to the
  strike-off).  Spheres cut by a face contribute exactly the part of their volume
  inside the box (the layer analysis' exact sphere-box volumes), so nothing is
  counted by centre.  The packing profile phi(z) over the same x-y box is reported
  too: a flat profile between the margins shows the box is bulk.

What differs from the real test, and is reported: the cup is millimetre-sized, so the
overburden at the measuring height is a few pascal against about 100 Pa in a 100 mL
ISO cup (`overburden_Pa`); a cohesive powder compacts under that difference, so the
simulated poured density is a lower bound of what the same spheres would give in a
full-size cup.  `gravity_factor` > 1 raises gravity during the settle only (a
centrifuge), to show that sensitivity.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.optimize import brentq
from scipy.spatial import cKDTree
from tqdm import tqdm

from ..errors import InputError, from_validation
from ..limits import MAX_SEEDS
from ..materials import Material, load_material
from ..stats import mean_halfwidth95
from .dem import SpreadCase, load_dem, pair_table, rayleigh_time_step
from .dem.params import PairScales, scaled_dem
from .dem.law import ContactLaw
from .dem.engine import GRAVITY, SKIN_FRACTION, Dem, Walls
from .dem.powder import coarse_grain_scale, make_powder, species_psds
from .layer.geometry import height_map, region_masses

#: solid fraction the powder mass is sized with for the fill height: the dense end of what
#: a pour gives (a pour from 25 mm packs the cohesive PEEK spheres at ~0.55, the impact
#: energy being ~500x the JKR adhesion work), so that the bed reaches the fill height
PACKING_GUESS = 0.55
#: mean overburden of a 100 mL ISO 60 cup (about 40 mm deep, filled at ~0.35 g/cm3): rho g H / 2
ISO60_CUP_DEPTH_M = 0.040
#: dynamic viscosity of air at room temperature (20-25 C), Pa s
AIR_VISCOSITY_PA_S = 1.8e-5
#: gravitational acceleration, m/s2
G = -float(GRAVITY[2])
#: the poured protocol before the air drag (issue 12): a drag-free fall from the ISO 60 funnel
#: height onto a sparse rain; 0.70 m/s at impact, ~60x the impact energy of a D50 sphere
#: arriving at its terminal velocity in air
DRAG_FREE_POUR = {"air_viscosity_Pa_s": 0.0, "drop_height_m": 0.025, "rain_solid_fraction": 0.12}


class BulkDensitySettings(BaseModel):
    """Every input of one simulated poured bulk-density test (SI units)."""

    model_config = ConfigDict(extra="forbid")
    # cup size in D50 of the (first) sphere species: 0.51 x 0.30 x 0.47 mm for PEEK, ~2200 spheres
    cup_length_d50: float = Field(11.0, gt=0, description="x distance between the two cup walls, in D50")
    cup_width_d50: float = Field(6.5, gt=0, description="y period of the cup, in D50")
    fill_height_d50: float = Field(10.0, gt=0, description="poured height the powder mass is sized for, in D50")
    drop_height_m: float = Field(0.025, ge=0, le=1.0, description="fall from the funnel outlet through air "
                                                                 "(ISO 60: 20-30 mm)")
    air_viscosity_Pa_s: float = Field(AIR_VISCOSITY_PA_S, ge=0, le=1e-3,
                                      description="Stokes drag of still air on every body, in the fall and in the "
                                                  "cup (0: none, the drag-free pour of DRAG_FREE_POUR)")
    rain_solid_fraction: float = Field(0.25, gt=0.0, le=0.3, description="solid fraction of the rain column")
    wall_sphere_radius_m: Optional[float] = Field(None, gt=0, description="cup wall lattice sphere radius "
                                                                          "(None: D50 / 2)")
    wall_margin_d90: float = Field(1.5, ge=0, description="measuring box distance from each wall, in D90")
    bottom_margin_d90: float = Field(1.5, ge=0, description="measuring box start above the bottom, in D90")
    top_margin_d90: float = Field(1.0, ge=0, description="strike-off depth below the surface, in D90")
    min_settle_time_s: float = Field(0.5e-3, ge=0, description="settle after the last body has landed")
    max_time_s: float = Field(15e-3, gt=0, description="simulated time limit of pour + settle")
    check_interval_s: float = Field(0.25e-3, gt=0, description="settle check every this simulated time")
    packing_tolerance: float = Field(0.002, gt=0, description="settled: box packing changed less than this "
                                                              "since the last check ...")
    settle_speed_m_s: float = Field(2e-3, gt=0, description="... and the median body speed is below this")
    gravity_factor: float = Field(1.0, ge=1.0, le=1000.0, description="gravity multiplier during the settle")
    profile_bin_d50: float = Field(0.5, gt=0, description="packing-profile bin height, in D50")
    # the particle model: as the spreading case (SpreadCase fields of the same names)
    psd_truncation: tuple[float, float] = (0.01, 0.99)
    shear_modulus_Pa: Optional[float] = Field(None, gt=0)
    fibre_coarse_grain: float = Field(1.0, ge=1.0, le=10.0)
    time_step_safety: float = Field(0.2, gt=0, le=1.0)
    contact: ContactLaw = ContactLaw()
    pair_scales: PairScales = PairScales()

    @classmethod
    def build(cls, settings=None) -> "BulkDensitySettings":
        """From None / a dict / a model; bad values -> InputError (field, value, allowed)."""
        if isinstance(settings, cls):
            return settings
        try:
            return cls(**dict(settings or {}))
        except ValidationError as exc:
            raise from_validation(exc, "bulk density ") from None


class BulkDensityResult(BaseModel):
    """One simulated poured bulk-density test: rho_bulk,DEM and how it was measured."""

    model_config = ConfigDict(extra="forbid")
    material: str
    seed: int
    density_kg_m3: float = Field(description="rho_bulk,DEM: mass in the measuring box / its volume")
    density_g_cm3: float
    packing_fraction: float = Field(description="solid volume in the measuring box / its volume")
    tap_density_g_cm3: float = Field(description="the material's measured (tap) density, METHOD 1.3")
    ratio_to_tap: float = Field(description="rho_bulk,DEM / measured tap density")
    spheres: int = Field(description="powder spheres (clump spheres included)")
    bodies: int
    wall_spheres: int
    mass_in_box_kg: float
    box_m: tuple[float, float, float, float, float, float] = Field(
        description="measuring box x0, x1, y0, y1, z0, z1 (z1 = strike-off height)")
    surface_p5_m: float = Field(description="5th percentile of the top surface over the box")
    overburden_Pa: float = Field(description="weight per area of the powder above the box middle")
    iso60_overburden_Pa: float = Field(description="the same at mid-depth of a 100 mL ISO 60 cup")
    profile_z_m: list[float]
    profile_packing: list[float]
    impact_speed_m_s: float = Field(description="arrival speed of a D50 sphere from drop_height_m")
    time_step_s: float
    steps: int
    simulated_time_s: float
    kinetic_energy_per_body_J: float
    median_speed_m_s: float
    settled: bool = Field(description="the box packing stopped changing and the bodies came to rest")
    particles_lost: int
    wall_s: float
    settings: BulkDensitySettings


def measure_box(position_m, radius_m, density_kg_m3, species, solid_density_kg_m3, box_m,
                period_y_m: float = 0.0) -> tuple[float, float]:
    """(mass kg, packing fraction) inside box (x0, x1, y0, y1, z0, z1).

    Exact partial volumes of the spheres cut by a face (layer.geometry.region_masses);
    `density_kg_m3` is each sphere's effective density (clumps: overlaps removed, see
    ParticleState), `solid_density_kg_m3[s]` the solid density of species s.
    """
    x0, x1, y0, y1, z0, z1 = map(float, box_m)
    if not (x1 > x0 and y1 > y0 and z1 > z0):
        raise InputError("measuring box", box_m, "needs x1 > x0, y1 > y0, z1 > z0")
    spec = np.asarray(species, np.int64)
    rho_s = np.asarray(solid_density_kg_m3, float)
    m = region_masses(position_m, radius_m, density_kg_m3, spec, np.ones(len(radius_m), bool),
                      np.array([x0, x1]), np.array([y0, y1]), z0, z1, period_y_m, n_species=len(rho_s))
    per_species = m[0, 0, :]
    vol = (x1 - x0) * (y1 - y0) * (z1 - z0)
    return float(per_species.sum()), float((per_species / rho_s).sum() / vol)


def packing_profile(position_m, radius_m, density_kg_m3, species, solid_density_kg_m3, x_range_m,
                    y_range_m, z_edges_m, period_y_m: float = 0.0) -> np.ndarray:
    """Packing fraction in each z bin of an x-y box (exact partial volumes)."""
    return np.array([measure_box(position_m, radius_m, density_kg_m3, species, solid_density_kg_m3,
                                 (*x_range_m, *y_range_m, a, b), period_y_m)[1]
                     for a, b in zip(z_edges_m[:-1], z_edges_m[1:])])


def _wall_lattice(x_face: float, side: int, r: float, width: float, height: float) -> np.ndarray:
    """Centres of a square lattice (spacing r) of spheres whose surface is the plane x = x_face."""
    ny = max(1, int(math.ceil(width / r)))
    nz = max(1, int(math.ceil(height / r))) + 1
    yy, zz = np.meshgrid((np.arange(ny) + 0.5) * width / ny, np.arange(nz) * r, indexing="ij")
    x = np.full(yy.size, x_face - side * r)
    return np.column_stack([x, yy.ravel(), zz.ravel()])


def rain_positions(bodies, length_m: float, width_m: float, height_m: float, rng: np.random.Generator,
                   max_rounds: int = 500) -> np.ndarray:
    """Sphere positions of bodies (offsets, radii) scattered overlap-free over a column.

    Each body gets a random orientation about z and a centre uniform in
    [R_b, length - R_b] x [0, width) (periodic) x [R_b, height - R_b], R_b its bounding
    radius, so it clears the cup walls; of two overlapping bodies (by bounding spheres)
    the smaller is drawn again, until none overlaps.  Returns (sum n, 3), y wrapped into [0, width)."""
    nb = len(bodies)
    ang = rng.uniform(0, 2 * np.pi, nb)
    offs, Rb = [], np.empty(nb)
    for k, ((o, r), a) in enumerate(zip(bodies, ang)):
        c, s_ = math.cos(a), math.sin(a)
        o = np.asarray(o, float)
        o = np.column_stack([c * o[:, 0] - s_ * o[:, 1], s_ * o[:, 0] + c * o[:, 1], o[:, 2]])
        offs.append(o)
        Rb[k] = float(np.max(np.linalg.norm(o, axis=1) + np.asarray(r, float)))
    if np.any(2 * Rb >= length_m) or np.any(2 * Rb >= height_m):
        raise InputError("cup", (length_m, height_m), "is smaller than a body; make it larger")

    def draw(idx):
        cen[idx, 0] = rng.uniform(Rb[idx], length_m - Rb[idx])
        cen[idx, 1] = rng.uniform(0.0, width_m, len(idx))
        cen[idx, 2] = rng.uniform(Rb[idx], height_m - Rb[idx])

    cen = np.empty((nb, 3))
    draw(np.arange(nb))
    big = 10.0 * (length_m + height_m)
    for _ in range(max_rounds):
        tree = cKDTree(cen, boxsize=[big, width_m, big])
        pairs = tree.query_pairs(2.0 * float(Rb.max()), output_type="ndarray")
        if len(pairs):
            d = cen[pairs[:, 0]] - cen[pairs[:, 1]]
            d[:, 1] -= width_m * np.round(d[:, 1] / width_m)
            pairs = pairs[np.linalg.norm(d, axis=1) < (Rb[pairs[:, 0]] + Rb[pairs[:, 1]]) * (1 + 1e-6)]
        if not len(pairs):
            break
        # the smaller body of each pair moves: a small one finds a gap, a big one hardly
        small = np.where(Rb[pairs[:, 0]] < Rb[pairs[:, 1]], pairs[:, 0], pairs[:, 1])
        draw(np.unique(small))
    else:
        raise InputError("rain_solid_fraction", None, "the rain is too dense to place the bodies apart")
    pos = np.concatenate([cen[k] + o for k, o in enumerate(offs)])
    pos[:, 1] -= width_m * np.floor(pos[:, 1] / width_m)
    return pos


def _par_with_cup_wall(par: np.ndarray) -> tuple[np.ndarray, int]:
    """The pair table with one more species, the cup wall, that interacts like the wall.

    pair_table's layout: species 0..S-1, index S the wall.  The new table has the wall
    sphere species at S and the wall at S + 1; (cup wall, cup wall) and (cup wall,
    wall) pairs never meet (fixed bodies)."""
    S = par.shape[0] - 1
    out = np.zeros((S + 2, S + 2, par.shape[2]))
    out[:S, :S] = par[:S, :S]
    for k in (S, S + 1):
        out[k, :S] = par[S, :S]
        out[:S, k] = par[:S, S]
    out[S, S + 1] = out[S + 1, S] = par[S, 0]
    return out, S


def stokes_fall(distance_m, speed0_m_s, terminal_m_s):
    """(time s, speed m/s) of a body that falls `distance_m` from downward speed speed0_m_s under
    gravity and Stokes drag, terminal_m_s its terminal velocity (inf: no drag, ballistic).

    With tau = v_t / g: v(t) = v_t + (v0 - v_t) e^(-t/tau), z(t) = v_t t + (v0 - v_t) tau (1 - e^(-t/tau))."""
    h, v0, vt = float(distance_m), float(speed0_m_s), float(terminal_m_s)
    if h <= 0.0:
        return 0.0, v0
    if not math.isfinite(vt):
        v = math.sqrt(v0 * v0 + 2.0 * G * h)
        return (v - v0) / G, v
    tau = vt / G
    z = lambda t: vt * t + (v0 - vt) * tau * -math.expm1(-t / tau) - h  # noqa: E731
    t = brentq(z, 0.0, h / vt + tau + h / max(v0, 1e-300), xtol=1e-15, rtol=1e-12)
    return t, vt + (v0 - vt) * math.exp(-t / tau)


def terminal_velocity(mass_kg, volume_m3, viscosity_Pa_s):
    """Stokes terminal velocity m g / (3 pi mu d) of bodies of volume-equivalent diameter d
    (inf without air)."""
    m, v = np.asarray(mass_kg, float), np.asarray(volume_m3, float)
    if viscosity_Pa_s <= 0.0:
        return np.full(m.shape, np.inf)
    return m * G / (3.0 * math.pi * viscosity_Pa_s * np.cbrt(6.0 / math.pi * v))


@dataclass
class Cup:
    """A filled cup: its engine, its powder and how it is measured (made by `fill_cup`).

    The per-sphere arrays (radius, effective density, species, powder mask) are in the engine's
    input order, the cup wall spheres last."""

    material: Material
    settings: BulkDensitySettings
    seed: int
    engine: Dem
    bodies: int
    spheres: int
    wall_spheres: int
    d50_m: float
    d90_m: float
    length_m: float
    width_m: float
    box_x_m: tuple[float, float]
    box_z0_m: float
    radius_m: np.ndarray
    density_kg_m3: np.ndarray
    species: np.ndarray
    solid_density_kg_m3: np.ndarray
    impact_speed_m_s: float          # arrival speed of a D50 sphere from the drop height
    land_time_s: float               # when the top of the rain has reached the fill height
    settled: bool = False
    median_speed_m_s: float = math.inf

    @property
    def moving(self) -> np.ndarray:
        """The free powder bodies still in the cup."""
        return (self.engine.bfixed == 0) & (self.engine.bactive != 0)

    def powder_now(self):
        """(positions, radii, effective densities, species) of the powder spheres in the cup."""
        eng = self.engine
        active = np.empty(eng.n_spheres, bool)
        active[eng.order] = eng.bactive[eng.sbody] != 0
        keep = active.copy()
        keep[self.spheres:] = False
        return eng.sphere_positions()[keep], self.radius_m[keep], self.density_kg_m3[keep], self.species[keep]

    def strike_off(self):
        """(box, mass, packing, surface p5) of the powder as it lies now (box None: no room)."""
        st, W = self.settings, self.width_m
        (x0, x1), z0 = self.box_x_m, self.box_z0_m
        P, Rr, RHO, SP = self.powder_now()
        _, _, hm = height_map(P, Rr, (x0, x1), (0.0, W), 0.25 * self.d50_m, 0.0, W)
        surf = float(np.percentile(hm, 5))
        z1 = surf - st.top_margin_d90 * self.d90_m
        if z1 - z0 < self.d90_m:
            return None, 0.0, math.nan, surf
        box = (x0, x1, 0.0, W, z0, z1)
        m, phi = measure_box(P, Rr, RHO, SP, self.solid_density_kg_m3, box, W)
        return box, m, phi, surf

    def settle(self, min_time_s: float, max_time_s: float, desc: str = "", progress: bool = False) -> bool:
        """Run until the box packing changes by less than packing_tolerance between two checks
        check_interval_s apart and the median body speed is below settle_speed_m_s, after at least
        min_time_s and at most max_time_s from now (simulated).  Returns whether it settled."""
        st, eng = self.settings, self.engine
        dt = eng.dt
        chunk = max(1, int(round(st.check_interval_s / dt)))
        start = eng.steps
        n_min = start + int(round(min_time_s / dt))
        n_max = start + max(1, int(round(max_time_s / dt)))
        bar = tqdm(total=n_max - start, unit="step", desc=desc, mininterval=1.0) if progress else None
        phi_prev, settled = math.nan, False
        try:
            while eng.steps < n_max:
                eng.run(min(chunk, n_max - eng.steps))
                eng.rebuild()     # a chunk that ends on a stale Verlet list must not start the next one
                mov = self.moving
                self.median_speed_m_s = float(np.median(np.linalg.norm(eng.bv[mov], axis=1))) if mov.any() else 0.0
                if bar is not None:
                    bar.n = eng.steps - start
                    bar.set_postfix_str(f"median speed {self.median_speed_m_s:.2e} m/s, packing {phi_prev:.4f}",
                                        refresh=False)
                    bar.refresh()
                if eng.steps >= n_min:
                    box, _, phi, _ = self.strike_off()
                    if box is None:       # the bed only compacts from here: no box will fit
                        break
                    settled = bool(abs(phi - phi_prev) < st.packing_tolerance
                                   and self.median_speed_m_s < st.settle_speed_m_s)
                    phi_prev = phi
                    if settled:
                        break
        finally:
            if bar is not None:
                bar.close()
        self.settled = settled
        return settled

    def result(self, wall_s: float) -> BulkDensityResult:
        """The cup as it lies now, struck off and weighed."""
        st, eng, mat, W = self.settings, self.engine, self.material, self.width_m
        box, m_box, phi, surf = self.strike_off()
        if box is None:
            raise InputError("fill_height_d50", st.fill_height_d50, f"the settled powder (surface {surf:.3g} m) "
                             "leaves less than one D90 between the bottom and top margins; pour more")
        P, Rr, RHO, SP = self.powder_now()
        x0, x1, _, _, z0, z1 = box
        vol = (x1 - x0) * W * (z1 - z0)
        edges = np.arange(0.0, surf + 1e-12, st.profile_bin_d50 * self.d50_m)
        prof = packing_profile(P, Rr, RHO, SP, self.solid_density_kg_m3, (x0, x1), (0.0, W), edges, W)
        rho_b = m_box / vol
        tap = mat.powder.tap_density_kg_m3
        mov = self.moving
        ke = eng.kinetic_energy() / max(1, int(np.count_nonzero(mov)))
        return BulkDensityResult(
            material=mat.key, seed=self.seed, density_kg_m3=rho_b, density_g_cm3=rho_b / 1000.0,
            packing_fraction=phi, tap_density_g_cm3=tap / 1000.0, ratio_to_tap=rho_b / tap, spheres=self.spheres,
            bodies=self.bodies, wall_spheres=self.wall_spheres, mass_in_box_kg=m_box, box_m=box, surface_p5_m=surf,
            overburden_Pa=rho_b * G * (surf - 0.5 * (z0 + z1)), iso60_overburden_Pa=rho_b * G * 0.5 * ISO60_CUP_DEPTH_M,
            profile_z_m=list(0.5 * (edges[1:] + edges[:-1])), profile_packing=[float(v) for v in prof],
            impact_speed_m_s=self.impact_speed_m_s, time_step_s=eng.dt, steps=int(eng.steps),
            simulated_time_s=float(eng.time_s), kinetic_energy_per_body_J=float(ke),
            median_speed_m_s=self.median_speed_m_s, settled=self.settled, particles_lost=int(eng.lost),
            wall_s=wall_s, settings=st)


def cup_geometry(material: str, settings: BulkDensitySettings, seed: int = 0):
    """(DEM data, the powder's case, D50, D90, cup length, width, fill height) of a cup, checked: the
    measuring box fits between the walls."""
    st = settings
    dem = scaled_dem(load_dem(material, st.shear_modulus_Pa), st.pair_scales)
    case = SpreadCase.build(material=str(material), powder_mass_kg=1e-9, seed=int(seed),
                            psd_truncation=tuple(st.psd_truncation), fibre_coarse_grain=st.fibre_coarse_grain,
                            shear_modulus_Pa=st.shear_modulus_Pa)
    psds = species_psds(case, dem)
    k0 = next((k for k, s in enumerate(dem.species) if s.shape == "sphere"), 0)
    d50, d90 = psds[k0].volume_quantile(0.5), psds[k0].volume_quantile(0.9)
    L, W, H = st.cup_length_d50 * d50, st.cup_width_d50 * d50, st.fill_height_d50 * d50
    if L - 2 * st.wall_margin_d90 * d90 < d90:
        raise InputError("wall_margin_d90", st.wall_margin_d90, f"leaves no measuring box in a cup of {L:g} m "
                         f"(cup_length_d50 {st.cup_length_d50:g}): make the cup longer")
    return dem, case, d50, d90, L, W, H


def fill_cup(material: str, seed: int, settings: BulkDensitySettings) -> Cup:
    """The cup with its walls and the powder's rain above its bottom, ready to fall (module doc)."""
    st = settings
    mat = load_material(material)
    dem, case, d50, d90, L, W, H = cup_geometry(material, st, seed)
    par = pair_table(dem, coarse_grain_scale(dem, st.fibre_coarse_grain), st.contact)
    par, wall_species = _par_with_cup_wall(par)
    case = case.model_copy(update={"powder_mass_kg": PACKING_GUESS * mat.solid.density_kg_m3 * L * W * H})
    rng = np.random.default_rng(seed)
    bodies = make_powder(case, dem, rng)
    rw = st.wall_sphere_radius_m or 0.5 * d50
    # --- cup walls and the rain above the cup ---
    wall_h = 2.5 * H           # the rain falls straight down: the walls need only hold the bed
    wpos = np.concatenate([_wall_lattice(0.0, +1, rw, W, wall_h), _wall_lattice(L, -1, rw, W, wall_h)])
    wrad = np.full(len(wpos), rw)
    solid = sum(b[3] * len(b[1]) * 4 / 3 * math.pi * b[1][0] ** 3 / dem.species[b[2]].density_kg_m3 for b in bodies)
    ppos = rain_positions([(b[0], b[1]) for b in bodies], L, W, solid / (st.rain_solid_fraction * L * W), rng)
    rad = np.concatenate([b[1] for b in bodies])
    rho = np.concatenate([np.full(len(b[1]), b[3]) for b in bodies])
    spec = np.concatenate([np.full(len(b[1]), b[2]) for b in bodies])
    cid, c = [], 0
    for b in bodies:
        if len(b[1]) > 1:
            cid.append(np.full(len(b[1]), c))
            c += 1
        else:
            cid.append(-np.ones(1, np.int64))
    cid = np.concatenate(cid)
    n_p = len(rad)
    # each body arrives from the funnel at the speed of its fall through still air
    mass = np.array([b[3] * np.sum(4 / 3 * math.pi * b[1] ** 3) for b in bodies])
    vol = mass / np.array([dem.species[b[2]].density_kg_m3 for b in bodies])
    vt = terminal_velocity(mass, vol, st.air_viscosity_Pa_s)
    v_in = np.array([stokes_fall(st.drop_height_m, 0.0, v)[1] for v in vt])
    m50 = mat.solid.density_kg_m3 * math.pi / 6 * d50 ** 3
    vt50 = float(terminal_velocity(m50, math.pi / 6 * d50 ** 3, st.air_viscosity_Pa_s))
    v50 = stokes_fall(st.drop_height_m, 0.0, vt50)[1]
    rmin = float(rad.min())
    rho_min = min(dem.species[b[2]].density_kg_m3 for b in bodies)
    dt = st.time_step_safety * rayleigh_time_step(rmin, rho_min, dem.shear_modulus_Pa, dem.poisson_ratio)
    vel = np.zeros((n_p + len(wpos), 3))
    vel[:n_p, 2] = -np.repeat(v_in, [len(b[1]) for b in bodies])
    top = float(ppos[:, 2].max())
    v_max = float(max(v_in.max(), stokes_fall(top, float(v_in.max()), float(vt.max()))[1]))
    eng = Dem(np.concatenate([ppos, wpos]), np.concatenate([rad, wrad]),
              np.concatenate([rho, np.full(len(wpos), mat.solid.density_kg_m3)]),
              np.concatenate([spec, np.full(len(wpos), wall_species)]), par, width_m=W, time_step_s=dt,
              clump_id=np.concatenate([cid, -np.ones(len(wpos), np.int64)]),
              fixed=np.r_[np.zeros(n_p, bool), np.ones(len(wpos), bool)], velocity_m_s=vel,
              walls=Walls(substrate=True), skin_m=SKIN_FRACTION * rmin, law=st.contact,
              domain=(-L, 2 * L, -1e-3, top + 10 * H), max_speed_m_s=20.0 * v_max + 5.0,
              air_viscosity_Pa_s=st.air_viscosity_Pa_s)
    x0, x1 = st.wall_margin_d90 * d90, L - st.wall_margin_d90 * d90
    # the top of the rain reaches the fill height (a D50 sphere's fall; the settle checks the rest)
    t_land = stokes_fall(max(0.0, top - H), v50, vt50)[0]
    return Cup(material=mat, settings=st, seed=int(seed), engine=eng, bodies=len(bodies), spheres=n_p,
               wall_spheres=len(wpos), d50_m=d50, d90_m=d90, length_m=L, width_m=W, box_x_m=(x0, x1),
               box_z0_m=st.bottom_margin_d90 * d90, radius_m=np.concatenate([rad, wrad]),
               density_kg_m3=np.concatenate([rho, np.zeros(len(wpos))]),
               species=np.concatenate([spec, np.zeros(len(wpos), np.int64)]),
               solid_density_kg_m3=np.array([s.density_kg_m3 for s in dem.species]),
               impact_speed_m_s=v50, land_time_s=t_land)


def pour(material: str = "peek", *, seed: int = 0, settings: BulkDensitySettings | dict | None = None,
         progress: bool = False) -> Cup:
    """Fill the cup and let the powder settle (the poured state, before any tap)."""
    st = BulkDensitySettings.build(settings)
    cup = fill_cup(material, seed, st)
    eng = cup.engine
    if st.gravity_factor != 1.0:      # a centrifuge after the rain has landed
        eng.run(int(round(min(cup.land_time_s, st.max_time_s) / eng.dt)))
        eng.rebuild()
        eng.gravity = GRAVITY * st.gravity_factor
    cup.settle(max(0.0, cup.land_time_s + st.min_settle_time_s - eng.time_s), st.max_time_s - eng.time_s,
               f"bulk density {cup.material.key} s{seed}", progress)
    eng.gravity = GRAVITY
    return cup


def simulated_bulk_density(material: str = "peek", *, seed: int = 0, settings: BulkDensitySettings | dict | None = None,
                           progress: bool = False) -> BulkDensityResult:
    """Pour the material's DEM powder into a cup, settle, strike off, measure (module doc)."""
    t_wall = time.perf_counter()
    cup = pour(material, seed=seed, settings=settings, progress=progress)
    return cup.result(time.perf_counter() - t_wall)


class BulkDensitySummary(BaseModel):
    """rho_bulk,DEM over several seeds: the runs, their mean and 95 % half-width (bulk_density.json)."""

    model_config = ConfigDict(extra="forbid")
    material: str
    density_kg_m3: float
    density_g_cm3: float
    density_ci95_kg_m3: Optional[float]          # None with one seed
    packing_fraction: float
    tap_density_g_cm3: float
    ratio_to_tap: float
    seeds: list[int]
    runs: list[BulkDensityResult]


def check_seeds(seeds) -> list[int]:
    """1 to MAX_SEEDS seeds, each an integer in [0, 2**32 - 1]."""
    seeds = list(seeds)
    if not 1 <= len(seeds) <= MAX_SEEDS or any(isinstance(s, bool) or not isinstance(s, (int, np.integer))
                                               or not 0 <= s <= 2**32 - 1 for s in seeds):
        raise InputError("seeds", seeds if len(seeds) <= 10 else f"{len(seeds)} seeds",
                         f"must be 1 to {MAX_SEEDS} seeds, each an integer in [0, 2**32 - 1]")
    return [int(s) for s in seeds]


def summarize(runs: list[BulkDensityResult]) -> BulkDensitySummary:
    """The mean of poured cups, with its 95 % interval."""
    rho = np.array([r.density_kg_m3 for r in runs])
    hw = mean_halfwidth95(rho) if len(rho) > 1 else None
    tap = runs[0].tap_density_g_cm3
    return BulkDensitySummary(material=runs[0].material, density_kg_m3=float(rho.mean()),
                              density_g_cm3=float(rho.mean()) / 1000.0, density_ci95_kg_m3=hw,
                              packing_fraction=float(np.mean([r.packing_fraction for r in runs])),
                              tap_density_g_cm3=tap, ratio_to_tap=float(rho.mean()) / 1000.0 / tap,
                              seeds=[r.seed for r in runs], runs=runs)


def bulk_density_over_seeds(material: str = "peek", *, seeds=(0,), settings=None,
                            progress: bool = False) -> BulkDensitySummary:
    """simulated_bulk_density for each seed, and the mean with its 95 % interval."""
    return summarize([simulated_bulk_density(material, seed=s, settings=settings, progress=progress)
                      for s in check_seeds(seeds)])


def plot_packing_profile(runs: list[BulkDensityResult], path) -> str:
    """Packing fraction against height in the measuring columns, each seed, with the box marked."""
    from ..plotting import Figure, save_png
    rho = float(np.mean([r.density_g_cm3 for r in runs]))
    fig = Figure(figsize=(5.0, 4.2))
    ax = fig.subplots()
    for r in runs:
        z = np.asarray(r.profile_z_m) * 1e3
        ax.plot(r.profile_packing, z, "-o", ms=3, label=f"seed {r.seed}: box {r.packing_fraction:.3f}")
        ax.axhspan(r.box_m[4] * 1e3, r.box_m[5] * 1e3, color="tab:green", alpha=0.08)
    ax.set_xlabel("packing fraction")
    ax.set_ylabel("height above the cup bottom (mm)")
    ax.set_title(f"{runs[0].material}: poured cup, rho_bulk,DEM = {rho:.3f} g/cm³\n"
                 f"(measured tap density {runs[0].tap_density_g_cm3:.3f} g/cm³; shaded: measuring box)", fontsize=9)
    ax.legend(fontsize=7)
    return str(save_png(fig, path, dpi=120))
