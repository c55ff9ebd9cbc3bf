"""Linear thermo-elastic material of the consolidated polymer (METHOD 1.3, 3.1).

Why a table integral: alpha_T jumps at the glass transition (PEEK: 4.7e-5 1/K
below Tg, about twice above), so the thermal strain is the integral
eps_th(T) = int_{T_ref}^{T} alpha(s) ds of the piecewise-linear table (held
constant beyond its ends), not alpha * (T - T_ref).  It is tabulated once on a
fine uniform grid as a cumulative integral A(T), exact for piecewise-linear
alpha between grid points, and eps_th = A(T) - A(T_ref).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError, require_positive
from ...materials import Material, as_table

T_GRID_MIN_C = -273.0
T_GRID_MAX_C = 3000.0
T_GRID_STEP_C = 0.05


@dataclass(frozen=True)
class ElasticProperties:
    """E, nu, yield stress and the alpha(T) table of the stress-bearing (consolidated) solid."""
    elastic_modulus_Pa: float
    poisson_ratio: float
    yield_stress_Pa: float
    alpha_T_C: np.ndarray        # table temperatures (C), increasing
    alpha_per_K: np.ndarray      # table values (1/K)

    def __post_init__(self):
        require_positive("elastic_modulus_Pa", self.elastic_modulus_Pa)
        nu = self.poisson_ratio
        try:
            ok = -1.0 < float(nu) < 0.5
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError("poisson_ratio", nu, "must lie in the open interval (-1, 0.5)")
        require_positive("yield_stress_Pa", self.yield_stress_Pa)
        Tt = np.asarray(self.alpha_T_C, dtype=float)
        av = np.asarray(self.alpha_per_K, dtype=float)
        if Tt.ndim != 1 or Tt.shape != av.shape or len(Tt) < 1:
            raise InputError("thermal_expansion_per_K", (Tt.tolist(), av.tolist()),
                             "needs equally long temperature and value lists")
        if not (np.all(np.isfinite(Tt)) and np.all(np.isfinite(av))) or np.any(np.diff(Tt) <= 0):
            raise InputError("thermal_expansion_per_K temperature_C", Tt.tolist(),
                             "must be finite and strictly increasing")
        if np.any(av < 0) or np.any(av > 1e-2):
            raise InputError("thermal_expansion_per_K value", av.tolist(), "must lie in [0, 1e-2] 1/K")
        # cumulative integral A(T) on a uniform grid (trapezoid of the linear interpolant)
        grid = np.arange(T_GRID_MIN_C, T_GRID_MAX_C + 0.5 * T_GRID_STEP_C, T_GRID_STEP_C)
        a = np.interp(grid, Tt, av)
        A = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(grid))])
        object.__setattr__(self, "_grid", grid)
        object.__setattr__(self, "_A", A)

    @classmethod
    def from_material(cls, material: Material, **override) -> ElasticProperties:
        s = material.solid
        if s.thermal_expansion_per_K is None:
            raise InputError("material solid.thermal_expansion_per_K", material.key,
                             "is needed by the mechanics; add it to the material file")
        Tt, av = as_table(s.thermal_expansion_per_K)
        kw = {"elastic_modulus_Pa": s.elastic_modulus_Pa, "poisson_ratio": s.poisson_ratio,
                  "yield_stress_Pa": s.yield_stress_Pa, "alpha_T_C": np.atleast_1d(Tt).astype(float),
                  "alpha_per_K": np.atleast_1d(av).astype(float)}
        kw.update(override)
        return cls(**kw)

    @property
    def lame(self) -> tuple[float, float]:
        """(lambda, mu) of the solid."""
        E, nu = self.elastic_modulus_Pa, self.poisson_ratio
        return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))

    def expansion_integral(self, T_C) -> np.ndarray:
        """A(T) = int_{T_GRID_MIN}^{T} alpha dT; eps_th = A(T) - A(T_ref)."""
        T = np.asarray(T_C, dtype=float)
        if np.any(T < T_GRID_MIN_C) or np.any(T > T_GRID_MAX_C) or not np.all(np.isfinite(T)):
            raise InputError("temperature (C)", f"[{np.nanmin(T):.6g}, {np.nanmax(T):.6g}]",
                             f"must lie in [{T_GRID_MIN_C}, {T_GRID_MAX_C}]")
        return np.interp(T, self._grid, self._A)

    def thermal_strain(self, T_C, T_ref_C) -> np.ndarray:
        return self.expansion_integral(T_C) - self.expansion_integral(T_ref_C)
