"""Calibrate the powder's attenuation beta (and absorptivity A) on reference melt pools.

Least squares on relative residuals of width, depth and peak temperature RISE
above the preheat (so that the three figures weigh alike), over log(beta) and
log(A) (both positive).  The HAZ is reported but not fitted: it depends on the
outer threshold each source chose.  A calibrated A is an effective factor that
also absorbs the uncertainty of c_p(T) near the melt (METHOD 1.3): a warning is
given when it leaves [0.5, 1].
"""

from __future__ import annotations

import warnings

import numpy as np
from pydantic import ConfigDict
from scipy.optimize import least_squares

from ..errors import InputError
from ..io import read_csv
from ..materials import Material, load_material
from ..schema import Number, Record
from .thermal import BedProperties
from .thermal.properties import T_GRID_MAX_C
from .track import POWER_MAX_W, SPEED_MAX_MM_S, SPEED_MIN_MM_S, SinteringSettings, simulate_track

REFERENCE_COLUMNS = ["power_W", "speed_mm_s", "width_mm", "depth_mm", "peak_temperature_C"]


class ReferenceRow(Record):
    """A reference melt pool: its point (within a sweep point's range) and its figures."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)   # other columns (haz_mm, ...) pass
    power_W: Number(gt=0, le=POWER_MAX_W)
    speed_mm_s: Number(ge=SPEED_MIN_MM_S, le=SPEED_MAX_MM_S)
    width_mm: Number(gt=0, le=100.0)
    depth_mm: Number(gt=0, le=100.0)
    peak_temperature_C: Number(lt=T_GRID_MAX_C)    # the model's temperature range


def read_reference(path) -> list[dict]:
    rows = read_csv(path, REFERENCE_COLUMNS, what="reference melt-pool file")
    return [dict(r, **ReferenceRow.model_validate(r, where=f"reference row {i} ").model_dump(
        include=set(REFERENCE_COLUMNS))) for i, r in enumerate(rows, start=1)]


def calibrate(reference: list[dict], material: Material | str = "peek", *, fit_absorptivity: bool = False,
              settings: SinteringSettings | None = None, beta0_per_m: float = 8000.0,
              absorptivity0: float = 1.0, xtol: float = 1e-6) -> dict:
    """Fit beta (and A) to reference rows; xtol is the relative tolerance on the parameters."""
    material = load_material(material) if isinstance(material, str) else material
    s = settings or SinteringSettings()
    preheat = material.powder.preheat_C if s.preheat_C is None else s.preheat_C
    props = BedProperties.from_material(material, porosity=s.porosity)
    for i, r in enumerate(reference, start=1):
        if not r["peak_temperature_C"] > preheat:
            raise InputError(f"reference row {i} peak_temperature_C", r["peak_temperature_C"],
                             f"must exceed the preheat {preheat} C")
    evals = []

    def model(params):
        beta = float(np.exp(params[0]))
        A = float(np.exp(params[1])) if fit_absorptivity else absorptivity0
        out = []
        for r in reference:
            mp, _ = simulate_track(material, r["power_W"], r["speed_mm_s"], s,
                                   attenuation_per_m=beta, absorptivity=A, props=props)
            out.append((mp.width_m * 1e3, mp.depth_m * 1e3, mp.peak_temperature_C, mp.haz_m * 1e3))
        evals.append(1)
        return beta, A, out

    def residuals(params):
        _, _, out = model(params)
        res = []
        for r, (w, d, T, _) in zip(reference, out):
            res += [(w - r["width_mm"]) / r["width_mm"], (d - r["depth_mm"]) / r["depth_mm"],
                    (T - r["peak_temperature_C"]) / (r["peak_temperature_C"] - preheat)]
        return np.asarray(res)

    x0 = [np.log(beta0_per_m)] + ([np.log(absorptivity0)] if fit_absorptivity else [])
    sol = least_squares(residuals, x0, x_scale=1.0, diff_step=1e-3, xtol=xtol, ftol=1e-3 * xtol ** 2)
    beta, A, out = model(sol.x)
    rows = []
    for r, (w, d, T, haz) in zip(reference, out):
        row = {"power_W": r["power_W"], "speed_mm_s": r["speed_mm_s"],
               "width_mm": w, "width_ref_mm": r["width_mm"],
               "depth_mm": d, "depth_ref_mm": r["depth_mm"],
               "peak_temperature_C": T, "peak_temperature_ref_C": r["peak_temperature_C"],
               "haz_mm": haz, "haz_ref_mm": r.get("haz_mm")}
        row["width_rel_error"] = (w - r["width_mm"]) / r["width_mm"]
        row["depth_rel_error"] = (d - r["depth_mm"]) / r["depth_mm"]
        row["peak_rise_rel_error"] = (T - r["peak_temperature_C"]) / (r["peak_temperature_C"] - preheat)
        rows.append(row)
    warn = ""
    if fit_absorptivity and not 0.5 <= A <= 1.0:
        warn = (f"calibrated absorptivity A = {A:.3f} lies outside the physical range [0.5, 1]: "
                "it is an effective factor that also absorbs model error (e.g. c_p near the melt)")
        warnings.warn(warn, stacklevel=2)
    return {"material": material.key, "attenuation_per_m": beta, "absorptivity": A,
            "fit_absorptivity": fit_absorptivity, "penetration_depth_mm": 1e3 / beta,
            "rms_relative_residual": float(np.sqrt(np.mean(sol.fun ** 2))),
            "model_evaluations": len(evals), "settings": s.model_dump(), "rows": rows, "warning": warn}


def apply_calibration(material: Material, calibration: dict, what: str = "calibration file") -> Material:
    """The material with the optics of a calibration.json (each value checked: finite, in range)."""
    if not isinstance(calibration, dict):
        raise InputError(what, type(calibration).__name__, "must be a JSON object (calibration.json)")
    missing = [k for k in ("attenuation_per_m", "absorptivity") if k not in calibration]
    if missing:
        raise InputError(what, missing, "must hold numeric 'attenuation_per_m' and 'absorptivity'")
    return material.with_optics(calibration["attenuation_per_m"], calibration["absorptivity"],
                                note=f"from calibration file ({calibration.get('material', '?')})",
                                where=f"{what} ")
