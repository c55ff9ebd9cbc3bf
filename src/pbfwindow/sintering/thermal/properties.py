"""Bed properties: the powder -> dense transition of METHOD 1.3 as lookup tables.

Modelling choices (documented in docs/thermal.md):
* Consolidation phi in [0, 1] is the melt fraction reached so far,
  clip((T_max_so_far - T_onset) / (T_end - T_onset), 0, 1): linear mushy
  interpolation between melt onset and end, and material that melted stays
  consolidated when it cools (phi never decreases).
* Conductivity follows consolidation: k = k_solid(T) * (1 - porosity * (1 - phi)).
* Heat capacity per unit of the ORIGINAL (mesh) volume stays rho_powder * c_p(T):
  the mesh does not shrink as the powder densifies, so raising the density of a
  cell would create mass that was never there.  Energy is then conserved exactly
  by the enthalpy formulation (tests/sintering/thermal/test_energy.py).
* Latent heat and crystallinity are left out as in the reference model;
  `latent_heat_J_kg` adds an optional melting enthalpy distributed uniformly over the
  melting range (off by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...materials import Material, as_table

T_GRID_MIN_C = -50.0
T_GRID_MAX_C = 3000.0
T_GRID_STEP_C = 0.5


@dataclass(frozen=True)
class BedProperties:
    porosity: float
    rho_powder_kg_m3: float
    melt_onset_C: float
    melt_end_C: float
    emissivity: float
    convection_W_m2K: float
    T_grid_C: np.ndarray      # uniform temperature grid
    h_grid_J_m3: np.ndarray   # volumetric enthalpy rho_powder * int c_p dT (+ latent) on the grid
    ksolid_grid_W_mK: np.ndarray  # dense-solid conductivity on the grid
    cp_min_J_kgK: float
    k_max_W_mK: float

    @classmethod
    def from_material(cls, material: Material, porosity: float | None = None,
                      latent_heat_J_kg: float = 0.0) -> "BedProperties":
        p = material.porosity if porosity is None else float(porosity)
        rho_p = (1.0 - p) * material.solid.density_kg_m3
        th = material.thermal
        T = np.arange(T_GRID_MIN_C, T_GRID_MAX_C + T_GRID_STEP_C / 2, T_GRID_STEP_C)
        cT, cv = as_table(th.specific_heat_J_kgK)
        cp = np.interp(T, cT, cv)
        if latent_heat_J_kg > 0:
            lo, hi = th.melt_onset_C, th.melt_end_C
            cp = cp + np.where((T >= lo) & (T <= hi), latent_heat_J_kg / (hi - lo), 0.0)
        # exact trapezoid of the (piecewise-linear) c_p on the grid
        h = rho_p * np.concatenate([[0.0], np.cumsum(0.5 * (cp[1:] + cp[:-1]) * np.diff(T))])
        kT, kv = as_table(th.conductivity_W_mK)
        ks = np.interp(T, kT, kv)
        return cls(porosity=p, rho_powder_kg_m3=rho_p, melt_onset_C=th.melt_onset_C,
                   melt_end_C=th.melt_end_C, emissivity=th.emissivity,
                   convection_W_m2K=th.convection_W_m2K, T_grid_C=T, h_grid_J_m3=h,
                   ksolid_grid_W_mK=ks, cp_min_J_kgK=float(cp.min()), k_max_W_mK=float(ks.max()))

    def enthalpy(self, T_C):
        return np.interp(T_C, self.T_grid_C, self.h_grid_J_m3)

    def temperature(self, h_J_m3):
        return np.interp(h_J_m3, self.h_grid_J_m3, self.T_grid_C)

    def conductivity(self, T_C, phi):
        return np.interp(T_C, self.T_grid_C, self.ksolid_grid_W_mK) * (1.0 - self.porosity * (1.0 - phi))
