"""Calibrate the DEM powder on the material's tap density (stage 1, as stage 2 is calibrated on
melt pools: pbfwindow.sintering.calibration).

One parameter is fitted: a multiplier p on a particle-particle pair coefficient of the material
(PARAMETERS: the surface energy by default, or the rolling or the sliding friction), at a given
contact law and shear modulus, so that the tapped density of the DEM cup
(pbfwindow.spreading.tap_density, the mean over `seeds` cups) matches the target, the
material's tap density, within `tolerance`.

* Prior: p = 1, the published value, read in the law's convention (by default EDEM's: cohesion
  `jkr_edem`, rolling `edem`, the conventions the published parameters were calibrated with) at
  the study's shear modulus.
* Search (`monotone_root`): in x = ln p, where the density falls as p rises (more cohesion or
  friction, a looser packing).  From x = 0 it steps towards the target (ln `step_factor`, or
  the secant of the last two points, at most ln max_step_factor) until two points bracket it,
  then regula falsi with the Illinois rule inside the bracket; it stops at a point within the
  tolerance or after `max_evaluations`.  Each evaluation is `seeds` cups, run in parallel
  through pbfwindow.sweep and each stored as it finishes: the same command resumes an
  interrupted calibration, since the points it visits follow from the stored results.
* Result (`PowderCalibration`, powder_calibration.json): the evaluated point nearest the
  target (`converged` when within the tolerance), its uncertainty over the seeds (the 95 %
  half-width of the seeds' mean density over the local slope d rho / d ln p), every
  evaluated point with each seed's poured and tapped density, and the angle of repose of the
  calibrated powder (spreading.dem.repose, one heap per seed).
* `apply_powder_calibration` gives a spreading case (a SpreadCase or its fields) the
  calibrated powder: the law, the shear modulus, the particle model (PSD truncation, fibre
  coarse-graining) and the multiplier (SpreadCase.pair_scales).
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numba
import numpy as np
from pydantic import Field

from ..errors import InputError
from ..materials import load_material
from ..schema import Number, Record
from ..stats import mean_halfwidth95
from ..sweep import PointFailed, check_workers, run_points
from .bulk_density import BulkDensitySettings, check_seeds, cup_geometry
from .dem import SpreadCase
from .dem.engine import BlowUpError
from .dem.law import ContactLaw
from .dem.params import PairScales, load_dem
from .dem.repose import angle_of_repose
from .study import STUDY_SHEAR_MODULUS_PA, _in_dask_worker, study_fibre_coarse_grain
from .tap_density import TapSettings, tapped_density

#: the fitted parameter's name -> the PairScales field it sets
PARAMETERS = {"surface_energy_scale": "surface_energy", "rolling_friction_scale": "rolling_friction",
              "friction_scale": "friction"}
DEFAULT_PARAMETER = "surface_energy_scale"
#: EDEM's conventions, those the published pair parameters were calibrated with (docs/dem.md)
EDEM_LAW = ContactLaw(cohesion="jkr_edem", rolling="edem")
#: the multiplier's search range
BOUNDS = (1e-3, 1e3)


def monotone_root(f: Callable[[float], float], target: float, *, tolerance: float, max_evaluations: int,
                  x0: float = 0.0, step: float = math.log(2.0), max_step: float = math.log(4.0),
                  bounds: tuple[float, float] = (-math.inf, math.inf)) -> list[tuple[float, float]]:
    """The points (x, f(x)) visited on the way to f(x) = target, f decreasing in x; the last one
    is within `tolerance` (absolute) of the target unless the budget or the bounds ran out.

    Outside a bracket: a step towards the target, the secant's (last two points) where it
    points the right way, clipped to [step / 2, max_step]; inside: regula falsi, Illinois."""
    lo, hi = bounds
    pts: list[tuple[float, float]] = []

    def ev(x):
        pts.append((float(x), float(f(x))))
        return pts[-1][1] - target

    r = ev(x0)
    above = below = None          # the bracket: (x, residual) with residual > 0 (x too small) / < 0
    side = 0
    while abs(r) > tolerance and len(pts) < max_evaluations:
        x, _ = pts[-1]
        if r > 0:
            above = (x, r)
        else:
            below = (x, r)
        if above is not None and below is not None:
            (xa, ra), (xb, rb) = above, below
            xn = xb - rb * (xb - xa) / (rb - ra)
            new_side = 1 if r > 0 else -1          # Illinois: halve the end that stayed twice
            if new_side == side:
                if r > 0:
                    below = (xb, 0.5 * rb)
                else:
                    above = (xa, 0.5 * ra)
                (xa, ra), (xb, rb) = above, below
                xn = xb - rb * (xb - xa) / (rb - ra)
            side = new_side
        else:
            direction = 1.0 if r > 0 else -1.0
            dx = step
            if len(pts) >= 2:
                (x1, y1), (x2, y2) = pts[-2], pts[-1]
                slope = (y2 - y1) / (x2 - x1) if x2 != x1 else 0.0
                if slope < 0:
                    dx = min(max(abs(r / slope), 0.5 * step), max_step)
            xn = min(max(x + direction * dx, lo), hi)
            if xn == x:                            # at a bound, still on the same side: no root inside
                break
        r = ev(xn)
    return pts


class SeedPoint(Record):
    """One cup of an evaluated point."""

    seed: int
    poured_density_kg_m3: Number(gt=0)
    tapped_density_kg_m3: Number(gt=0)
    hausner_ratio: Number(gt=0)
    taps: int
    converged: bool


class EvaluatedPoint(Record):
    """The cups of one value of the multiplier."""

    value: Number(gt=0)
    tapped_density_kg_m3: Number(gt=0)           # mean over the seeds
    tapped_density_ci95_kg_m3: Number(ge=0, optional=True) = None
    poured_density_kg_m3: Number(gt=0)
    seeds: list[SeedPoint]


class PowderCalibration(Record):
    """powder_calibration.json: the fitted multiplier, its uncertainty, the powder it belongs to
    (material, law, shear modulus, particle model), every evaluated point and the AoR."""

    material: str
    parameter: str
    value: Number(gt=0)
    value_ci95: Optional[tuple[float, float]] = None      # from the seeds' spread and the local slope
    target_density_kg_m3: Number(gt=0)
    tolerance_fraction: Number(gt=0, lt=1)
    tapped_density_kg_m3: Number(gt=0)
    tapped_density_ci95_kg_m3: Number(ge=0, optional=True) = None
    poured_density_kg_m3: Number(gt=0)
    hausner_ratio: Number(gt=0)
    converged: bool
    law: ContactLaw
    shear_modulus_Pa: Number(gt=0)
    psd_truncation: tuple[float, float]
    fibre_coarse_grain: Number(ge=1)
    pair_scales: PairScales
    seeds: list[int]
    evaluations: list[EvaluatedPoint]
    angle_of_repose_deg: Number(optional=True) = None
    angle_of_repose_per_seed_deg: list[float] = Field(default_factory=list)
    cup_settings: BulkDensitySettings
    tap_settings: TapSettings


def check_parameter(parameter: str) -> str:
    if parameter not in PARAMETERS:
        raise InputError("parameter", parameter, f"must be one of {sorted(PARAMETERS)}")
    return parameter


def check_law(law) -> ContactLaw:
    """A ContactLaw from a model, its fields (dict) or its key text 'normal+cohesion+...' ."""
    if isinstance(law, ContactLaw):
        return law
    try:
        if isinstance(law, str):
            return ContactLaw.from_key(law) if "+" in law else ContactLaw.model_validate_json(law)
        return ContactLaw.model_validate(law)
    except (ValueError, TypeError) as exc:
        msg = str(exc).splitlines()
        raise InputError("law", law, next((m.strip() for m in msg if "unknown" in m or "needs" in m),
                                          "must name one sub-model per slot (normal, cohesion, damping, "
                                          "tangential, rolling)")) from None


def check_target(material: str, target_density_kg_m3: float | None) -> float:
    """The target tapped density: the material's tap density unless given, below its solid density."""
    mat = load_material(material)
    t = mat.powder.tap_density_kg_m3 if target_density_kg_m3 is None else target_density_kg_m3
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t < mat.solid.density_kg_m3:
        raise InputError("target_density_kg_m3", t, f"must lie in (0, {mat.solid.density_kg_m3:g}), below the solid "
                                                   f"density of {mat.key}")
    return float(t)


def cup_point(task: dict) -> dict:
    """One cup of the calibration (a sweep point): the tapped-density test of a seed."""
    if _in_dask_worker():          # one numba thread per Dask worker: workers = cores
        numba.set_num_threads(1)
    try:
        r = tapped_density(task["material"], seed=task["seed"], settings=task["settings"], taps=task["taps"])
    except BlowUpError as exc:
        raise PointFailed(str(exc)) from None
    return r.model_dump(exclude={"poured": {"profile_z_m", "profile_packing"}})


def _check_cup(result: dict, task: dict) -> None:
    if result.get("seed") != task["seed"] or "tapped_density_kg_m3" not in result:
        raise ValueError("it is not this seed's tapped-density test")


def heap_point(task: dict) -> dict:
    """One heap of the calibrated powder (a sweep point): its angle of repose."""
    s = task["settings"]
    r = angle_of_repose(task["material"], seed=task["seed"], shear_modulus_Pa=s["shear_modulus_Pa"],
                        contact=ContactLaw.model_validate(s["contact"]),
                        pair_scales=PairScales.model_validate(s["pair_scales"]),
                        fibre_coarse_grain=s["fibre_coarse_grain"], **task.get("heap", {}))
    return {"seed": task["seed"], "angle_deg": r.angle_deg, "angle_later_deg": r.angle_later_deg}


def check_powder_calibration(material: str, *, parameter: str, law, shear_modulus_Pa, fibre_coarse_grain, seeds,
                             target_density_kg_m3, tolerance, max_evaluations, step_factor=2.0,
                             max_step_factor=4.0, cup=None, taps=None, workers=None):
    """Every input of a calibration checked before its first cup (one InputError naming the field):
    returns (law, seeds, target kg/m3, the cup's settings as a dict, the tap settings as a dict)."""
    check_parameter(parameter)
    law = check_law(law)
    seeds = check_seeds(seeds)
    target = check_target(material, target_density_kg_m3)
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not 0 < tolerance < 1:
        raise InputError("tolerance", tolerance, "must lie in (0, 1) (a fraction of the target)")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, int) or not 1 <= max_evaluations <= 50:
        raise InputError("max_evaluations", max_evaluations, "must be an integer in [1, 50]")
    for name, v in (("step_factor", step_factor), ("max_step_factor", max_step_factor)):
        if not 1.0 < v <= 100.0:
            raise InputError(name, v, "must lie in (1, 100]")
    check_workers(workers)
    base = BulkDensitySettings.build(cup).model_dump()
    base.update(contact=law.model_dump(), shear_modulus_Pa=shear_modulus_Pa)
    if fibre_coarse_grain is None:
        fibre_coarse_grain = study_fibre_coarse_grain(material, {}) or 1.0
    base["fibre_coarse_grain"] = fibre_coarse_grain
    cup_geometry(material, BulkDensitySettings.build(base))     # the cup and its measuring box
    base = BulkDensitySettings.build(base).model_dump()
    return law, seeds, target, base, TapSettings.build(taps).model_dump()


def calibrate_powder(material: str = "peek", *, parameter: str = DEFAULT_PARAMETER, law=EDEM_LAW,
                     shear_modulus_Pa: float | None = STUDY_SHEAR_MODULUS_PA,
                     fibre_coarse_grain: float | None = None, seeds=(0, 1, 2),
                     target_density_kg_m3: float | None = None, tolerance: float = 0.01,
                     max_evaluations: int = 8, step_factor: float = 2.0, max_step_factor: float = 4.0,
                     cup: BulkDensitySettings | dict | None = None, taps: TapSettings | dict | None = None,
                     store_dir=None, scheduler: str | None = None, workers: int | None = None,
                     repose: bool = True, heap: dict | None = None, progress: bool = False) -> PowderCalibration:
    """Fit the multiplier `parameter` so that the tapped DEM density matches the target (module doc).

    fibre_coarse_grain: None, the study's (spreading.study.study_fibre_coarse_grain: 3 for a blend);
    cup: the cup's settings (its contact, shear modulus and pair scales are set here); taps:
    TapSettings; store_dir: where each cup is stored (None: nowhere, no resume); heap:
    angle_of_repose keywords (particles, settle_time_s, ...)."""
    law, seeds, target, base, tp = check_powder_calibration(
        material, parameter=parameter, law=law, shear_modulus_Pa=shear_modulus_Pa,
        fibre_coarse_grain=fibre_coarse_grain, seeds=seeds, target_density_kg_m3=target_density_kg_m3,
        tolerance=tolerance, max_evaluations=max_evaluations, step_factor=step_factor,
        max_step_factor=max_step_factor, cup=cup, taps=taps, workers=workers)
    mat = load_material(material)
    field = PARAMETERS[parameter]
    evaluated: list[EvaluatedPoint] = []

    def settings_at(value: float) -> dict:
        return dict(base, pair_scales=PairScales(**{field: value}).model_dump())

    def evaluate(x: float) -> float:
        value = math.exp(x)
        tasks = [{"material": str(material), "seed": s, "settings": settings_at(value), "taps": tp} for s in seeds]
        out = run_points(cup_point, tasks, store_dir, scheduler=scheduler, workers=workers, progress=progress,
                         desc=f"{parameter} = {value:.4g}", check=_check_cup)
        if out.failed:
            raise PointFailed(f"{parameter} = {value:.4g}: {out.failed[0][1]}")
        runs = out.results
        rho = [r["tapped_density_kg_m3"] for r in runs]
        evaluated.append(EvaluatedPoint(
            value=value, tapped_density_kg_m3=float(np.mean(rho)),
            tapped_density_ci95_kg_m3=mean_halfwidth95(rho) if len(rho) > 1 else None,
            poured_density_kg_m3=float(np.mean([r["poured_density_kg_m3"] for r in runs])),
            seeds=[SeedPoint(seed=r["seed"], poured_density_kg_m3=r["poured_density_kg_m3"],
                             tapped_density_kg_m3=r["tapped_density_kg_m3"], hausner_ratio=r["hausner_ratio"],
                             taps=r["taps"], converged=r["converged"]) for r in runs]))
        return evaluated[-1].tapped_density_kg_m3

    monotone_root(evaluate, target, tolerance=tolerance * target, max_evaluations=max_evaluations,
                  step=math.log(step_factor), max_step=math.log(max_step_factor),
                  bounds=(math.log(BOUNDS[0]), math.log(BOUNDS[1])))
    best = min(evaluated, key=lambda p: abs(p.tapped_density_kg_m3 - target))
    chosen = settings_at(best.value)
    angles = []
    if repose:
        tasks = [{"material": str(material), "seed": s, "settings": chosen, "heap": dict(heap or {})} for s in seeds]
        out = run_points(heap_point, tasks, store_dir, scheduler=scheduler, workers=workers, progress=progress,
                         desc="angle of repose")
        angles = [r["angle_deg"] for r in out.results if r is not None]
    st = BulkDensitySettings.build(chosen)
    return PowderCalibration(
        material=mat.key, parameter=parameter, value=best.value, value_ci95=_interval(best, evaluated),
        target_density_kg_m3=target, tolerance_fraction=tolerance, tapped_density_kg_m3=best.tapped_density_kg_m3,
        tapped_density_ci95_kg_m3=best.tapped_density_ci95_kg_m3, poured_density_kg_m3=best.poured_density_kg_m3,
        hausner_ratio=best.tapped_density_kg_m3 / best.poured_density_kg_m3,
        converged=abs(best.tapped_density_kg_m3 - target) <= tolerance * target, law=law,
        shear_modulus_Pa=_shear_modulus(material, shear_modulus_Pa), psd_truncation=tuple(st.psd_truncation),
        fibre_coarse_grain=st.fibre_coarse_grain, pair_scales=st.pair_scales, seeds=seeds, evaluations=evaluated,
        angle_of_repose_deg=float(np.mean(angles)) if angles else None, angle_of_repose_per_seed_deg=angles,
        cup_settings=st, tap_settings=TapSettings.build(tp))


def _shear_modulus(material: str, shear_modulus_Pa: float | None) -> float:
    return float(load_dem(material, shear_modulus_Pa).shear_modulus_Pa)


def _interval(best: EvaluatedPoint, points: list[EvaluatedPoint]) -> tuple[float, float] | None:
    """The multiplier's 95 % interval: the seeds' half-width of the mean density at `best`
    over the local slope d rho / d ln p (the secant to the nearest other point); None without
    a second point, a spread or a falling slope."""
    others = [p for p in points if p.value != best.value]
    if not others or best.tapped_density_ci95_kg_m3 is None:
        return None
    near = min(others, key=lambda p: abs(math.log(p.value / best.value)))
    slope = (near.tapped_density_kg_m3 - best.tapped_density_kg_m3) / math.log(near.value / best.value)
    if not slope < 0:
        return None
    dx = best.tapped_density_ci95_kg_m3 / abs(slope)
    return (best.value * math.exp(-dx), best.value * math.exp(dx))


def apply_powder_calibration(case, calibration: dict | PowderCalibration, material: str | None = None,
                             what: str = "powder calibration file"):
    """The spreading case (a SpreadCase, or a dict of its fields) on the calibrated powder: the
    calibration's contact law, shear modulus, PSD truncation, fibre coarse-graining and pair
    scales replace the case's.  The calibration must be of the case's material (`material` where
    a dict names none)."""
    cal = calibration if isinstance(calibration, PowderCalibration) else \
        PowderCalibration.model_validate(calibration, where=f"{what} ")
    is_case = isinstance(case, SpreadCase)
    fields = case.model_dump() if is_case else dict(case or {})
    name = fields.get("material", material or "peek")
    key = load_material(name).key
    if cal.material != key:
        raise InputError(f"{what} material", cal.material, f"must be the runs' material {key!r}: a powder calibrated "
                                                           "as one material is not another's")
    fields.pop("rolling_model", None)           # the law is the calibration's, rolling included
    fields.update(contact=cal.law.model_dump(), shear_modulus_Pa=cal.shear_modulus_Pa,
                  psd_truncation=tuple(cal.psd_truncation), fibre_coarse_grain=cal.fibre_coarse_grain,
                  pair_scales=cal.pair_scales.model_dump())
    return SpreadCase.build(**fields) if is_case else fields
