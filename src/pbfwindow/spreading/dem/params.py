"""DEM material data: typed models of a material's `[dem]` table and pair tables.

The material TOML holds per-species data and per-pair contact coefficients
(METHOD 1.2).  Here they become a dense table indexed by (species_i, species_j),
where index S (= number of species) is the wall (roller and substrate), so the
same contact law serves particle-particle and particle-wall contacts; its columns are
the coefficients of the law's sub-models (`law.ContactLaw.columns`).
"""

from __future__ import annotations

import math
from typing import Literal, Optional

import numpy as np
from pydantic import BaseModel, Field, ValidationError, model_validator

from ...errors import InputError, from_validation
from ...materials import load_material
from ...schema import FINITE_INPUT
from .law import DEFAULT_LAW, ContactLaw, PairInput

class Elastic(BaseModel):
    model_config = FINITE_INPUT
    shear_modulus_Pa: float = Field(gt=0)
    poisson_ratio: float = Field(gt=-1.0, lt=0.5)

    @property
    def young_Pa(self) -> float:
        return 2.0 * self.shear_modulus_Pa * (1.0 + self.poisson_ratio)


class Species(BaseModel):
    model_config = FINITE_INPUT
    name: str
    shape: Literal["sphere", "fibre"] = "sphere"
    density_kg_m3: float = Field(gt=0)
    mass_fraction: float = Field(ge=0, le=1)
    d10_um: float = Field(gt=0)
    d50_um: float = Field(gt=0)
    d90_um: float = Field(gt=0)
    fibre_diameter_um: Optional[float] = Field(default=None, gt=0)

    @model_validator(mode="after")
    def _order(self):
        if not self.d10_um < self.d50_um < self.d90_um:
            raise ValueError(f"need d10 < d50 < d90, got {self.d10_um}, {self.d50_um}, {self.d90_um}")
        if self.shape == "fibre" and self.fibre_diameter_um is None:
            raise ValueError(f"fibre species {self.name!r} needs fibre_diameter_um")
        return self


class Pair(BaseModel):
    model_config = FINITE_INPUT
    friction: float = Field(ge=0)
    restitution: float = Field(gt=0, le=1)
    rolling_friction: float = Field(ge=0)
    surface_energy_J_m2: float = Field(default=0.0, ge=0)


class DemMaterial(BaseModel):
    """The `[dem]` table of a material (parsed from `Material.dem`)."""

    model_config = FINITE_INPUT
    shear_modulus_Pa: float = Field(gt=0)
    poisson_ratio: float = Field(gt=-1.0, lt=0.5)
    wall: Elastic
    species: list[Species]
    pairs: dict[str, Pair]

    @model_validator(mode="after")
    def _fractions(self):
        if not self.species:
            raise ValueError("needs at least one [[dem.species]]")
        names = [s.name for s in self.species]
        if len(set(names)) != len(names) or "wall" in names:
            raise ValueError(f"species names must be unique and not 'wall': {names}")
        tot = sum(s.mass_fraction for s in self.species)
        if abs(tot - 1.0) > 1e-6:
            raise ValueError(f"species mass fractions must sum to 1, got {tot}")
        return self

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.species)

    def pair(self, a: str, b: str) -> Pair:
        for key in (f"{a}-{b}", f"{b}-{a}"):
            if key in self.pairs:
                return self.pairs[key]
        raise InputError("dem pair", f"{a}-{b}", f"is missing from the material; has {sorted(self.pairs)}")


class PairScales(BaseModel):
    """Multipliers on the particle-particle pair coefficients: a powder calibration's fitted
    parameter (pbfwindow.spreading.powder_calibration).  The wall pairs keep the material's."""

    model_config = FINITE_INPUT
    surface_energy: float = Field(1.0, gt=0, le=1e4)
    rolling_friction: float = Field(1.0, ge=0, le=1e3)
    friction: float = Field(1.0, ge=0, le=1e3)

    @property
    def is_identity(self) -> bool:
        return self == PairScales()


#: PairScales field -> the Pair coefficient it multiplies
SCALED_COEFFICIENTS = {"surface_energy": "surface_energy_J_m2", "rolling_friction": "rolling_friction",
                       "friction": "friction"}


def scaled_dem(dem: DemMaterial, scales: PairScales | None) -> DemMaterial:
    """The DEM data with every particle-particle pair's coefficients multiplied by `scales`."""
    if scales is None or scales.is_identity:
        return dem
    particle = {f"{a}-{b}" for a in dem.names for b in dem.names}
    pairs = {k: p.model_copy(update={c: getattr(p, c) * getattr(scales, f) for f, c in SCALED_COEFFICIENTS.items()})
             if k in particle else p for k, p in dem.pairs.items()}
    return dem.model_copy(update={"pairs": pairs})


def load_dem(material: str, shear_modulus_Pa: float | None = None) -> DemMaterial:
    """Parse a material's DEM data; optionally override the particle shear modulus."""
    mat = load_material(material)
    if not mat.dem:
        raise InputError("material", material, "has no [dem] table (needed for spreading)")
    try:
        dem = DemMaterial.model_validate(mat.dem)
    except ValidationError as exc:
        raise from_validation(exc, f"material {material}: dem.") from None
    if shear_modulus_Pa is not None:
        if not shear_modulus_Pa > 0:
            raise InputError("shear_modulus_Pa", shear_modulus_Pa, "must be > 0")
        dem = dem.model_copy(update={"shear_modulus_Pa": float(shear_modulus_Pa)})
    return dem


def effective_moduli(a: Elastic, b: Elastic) -> tuple[float, float]:
    """Hertz E* and Mindlin G* of two bodies (Johnson 1985)."""
    Ea, Eb = a.young_Pa, b.young_Pa
    na, nb = a.poisson_ratio, b.poisson_ratio
    Es = 1.0 / ((1 - na**2) / Ea + (1 - nb**2) / Eb)
    Gs = 1.0 / (2 * (2 - na) * (1 + na) / Ea + 2 * (2 - nb) * (1 + nb) / Eb)
    return Es, Gs


def pair_table(dem: DemMaterial, surface_energy_scale: np.ndarray | None = None,
               law: ContactLaw = DEFAULT_LAW) -> np.ndarray:
    """Dense [S+1, S+1, len(law.columns)] table of the law's coefficients; index S is the wall.

    `surface_energy_scale[i, j]` multiplies the pair's surface energy (used by
    fibre coarse-graining).
    """
    S = len(dem.species)
    names = list(dem.names) + ["wall"]
    part = Elastic(shear_modulus_Pa=dem.shear_modulus_Pa, poisson_ratio=dem.poisson_ratio)
    tab = np.zeros((S + 1, S + 1, len(law.columns)))
    for i in range(S + 1):
        for j in range(S + 1):
            if i == S and j == S:
                continue
            p = dem.pair(names[i], names[j])
            Es, Gs = effective_moduli(dem.wall if i == S else part, dem.wall if j == S else part)
            w = p.surface_energy_J_m2
            if surface_energy_scale is not None:
                w *= float(surface_energy_scale[i, j])
            tab[i, j] = law.pair_row(PairInput(Es, Gs, p.friction, p.restitution, p.rolling_friction, w))
    return tab


def rayleigh_time_step(radius_m: float, density_kg_m3: float, shear_modulus_Pa: float,
                       poisson_ratio: float) -> float:
    """Rayleigh wave time of the smallest sphere: pi r sqrt(rho/G) / (0.1631 nu + 0.8766)."""
    return math.pi * radius_m * math.sqrt(density_kg_m3 / shear_modulus_Pa) / (
        0.1631 * poisson_ratio + 0.8766)
