"""The whole method in one command: spreading -> optimal layer -> sintering -> laser window.

Stage 1's spreading study gives the spreading window, the optimal (smallest
acceptable) thickness and the packing of the layer there; stage 2 runs with that
thickness and the measured powder porosity (1 - packing fraction) instead of the
tap-density value (or beside it: `porosity = "both"`), and gives the laser
window, contour and interior parameters.  Everything lands in study.json and a
self-contained report.html.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal, Optional

import numpy as np
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from .. import __version__
from ..coupling.handoff import hand_off
from ..coupling.mapping import sinter_on_layer
from ..errors import InputError, from_validation
from ..io import case_hash, claim_out_dir, inside, read_csv, read_json, read_toml, run_scope, write_json
from ..materials import Material, load_material
from ..schema import FINITE_INPUT, LayerThicknessMM, Number
from ..sintering.calibration import apply_calibration
from ..sintering.laser import DEFAULT_MACHINE, MachineLimits
from ..sintering.melt_pool import MeltPoolRow
from ..sintering.speed_dependence import speed_dependence
from ..sintering.track import (DEFAULT_MESH, SinteringSettings, SweepPoint, check_points, check_sweep,
                               check_window_points, parse_mesh, run_sinter)
from ..sintering.window import LaserWindow, NoWindow
from ..spreading.bulk_density import BulkDensityResult
from ..spreading.lammps.run import check_case_lammps
from ..spreading.powder_calibration import apply_powder_calibration
from ..spreading.study import (MAX_SEEDS, as_layer_region, check_layer_region, check_spreading_study,
                               run_spreading_study, study_cases)
from ..spreading.window import SpreadingWindow, make_criteria, thin_end_note
from .recipe import Recipe, candidate_layers, make_recipe, plain_reason, printable, with_speed_dependence
from .report import write_report


class SpreadingSection(BaseModel):
    model_config = FINITE_INPUT
    design: Literal["speed", "thickness", "both", "grid"] = "both"
    seeds: int = Field(3, ge=1, le=MAX_SEEDS)
    speeds_m_s: Optional[list[Number(gt=0)]] = None
    thicknesses_mm: Optional[list[LayerThicknessMM()]] = None
    choose_speed_m_s: Number(gt=0, optional=True) = None
    case: dict = Field(default_factory=dict)       # SpreadCase fields (bed, particles, ...)
    # a powder calibration file (`pbfwindow calibrate-powder`): the runs' (and the cup's) powder
    # becomes the calibrated one (spreading.powder_calibration.apply_powder_calibration)
    powder_calibration: Optional[str] = None
    engine: Literal["builtin", "lammps"] = "builtin"
    lammps: dict = Field(default_factory=dict)     # ranks, launcher (a known MPI launcher), timeout_s
    criteria: dict = Field(default_factory=dict)   # spreading_window.WindowCriteria fields
    # where every layer is measured: spreading.study.LayerRegion fields (margin_fraction,
    # run_in_m); empty: the study's region (STUDY_LAYER_REGION)
    layer_region: dict = Field(default_factory=dict)
    # rho_bulk,DEM: "simulate" (poured-cup test of the same spheres, cached), a value, or None (off)
    bulk_density_kg_m3: Number(gt=0) | Literal["simulate"] | None = "simulate"
    bulk_density_settings: dict = Field(default_factory=dict)   # spreading.bulk_density.BulkDensitySettings
    # seeds by precision: add seeds to a point until the 95 % half-width of its mean density
    # is <= target (None: `seeds` per point), at most max_seeds
    target_halfwidth_g_cm3: Number(gt=0, optional=True) = None
    max_seeds: int = Field(12, ge=2, le=MAX_SEEDS)
    bootstrap_resamples: int = Field(400, ge=10, le=100000)

    @field_validator("lammps")
    @classmethod
    def _no_program(cls, v):   # a case file is data: it never names a program to run
        return check_case_lammps(v, "spreading.lammps")

    @field_validator("criteria")
    @classmethod
    def _criteria(cls, v):
        make_criteria(v)
        return v

    @field_validator("layer_region")
    @classmethod
    def _region(cls, v):
        as_layer_region(v)
        return v


class SinteringSection(BaseModel):
    model_config = FINITE_INPUT
    points: Optional[list[SweepPoint]] = None   # [[power_W, speed_mm_s], ...] in the file; None: the default sweep
    mesh: str = DEFAULT_MESH
    # relative: the layer handed over relative to the calibration's state (coupling.handoff);
    # measured: the layer's own porosity; tap: the tap-density porosity; both: relative and
    # measured side by side; all: the three
    porosity: Literal["relative", "measured", "tap", "both", "all"] = "relative"
    # rho_ref of the hand-off: "tap", the measured tap density, so the layer goes to stage 2 on
    # absolute terms, porosity 1 - rho_layer / rho_solid, the basis of the optics' phi_ref: right
    # for a powder calibrated on the tap density (spreading.powder_calibration); "dem_cup": stage
    # 1's simulated cup rho_bulk,DEM (the layer relative to the DEM powder's own bulk, for a powder
    # that is not calibrated: the published one packs 1.3-1.7x the tap density); "auto" (default):
    # "tap" when [spreading] powder_calibration is set, else "dem_cup".
    # reference_density_kg_m3, when given, wins
    reference: Literal["auto", "tap", "dem_cup"] = "auto"
    reference_density_kg_m3: Number(gt=0, le=2.0e4, optional=True) = None
    reference_density_source: Optional[str] = None
    # when the optimal layer has no contour or interior point, try the other acceptable layers
    search_recipe: bool = True
    # P and v apart at equal E_P: the recipe's window edges at the machine's extreme speeds
    speed_dependence: bool = True
    calibration: Optional[str] = None
    fallback_layer_thickness_mm: LayerThicknessMM() = 0.13
    haz_outer_C: Number(optional=True) = None
    # also run the sweep on the spread layers themselves, mapped onto the thermal mesh:
    # the optimal layer and a poor one, windows side by side with the homogeneous bed
    heterogeneous: bool = False
    # (speed_m_s, thickness_mm); None: the least dense layer stage 1 rejected, else the least dense
    # one less dense than the optimal layer (pick_layers)
    poor_layer: Optional[tuple[Number(gt=0), LayerThicknessMM()]] = None
    smoothing_mm: Number(gt=0, optional=True) = None  # mapping smoothing length; None: the layer's D50

    @field_validator("points", mode="before")
    @classmethod
    def _points(cls, v):   # the one check of the case's points: typed here, passed down as they are
        return None if v is None else check_points(v, "sintering.points")

    @field_validator("mesh")
    @classmethod
    def _mesh(cls, v):
        try:
            parse_mesh(v)
        except InputError as exc:
            raise InputError("sintering.mesh", v, exc.allowed) from None
        return v


class MachineSection(BaseModel):
    model_config = FINITE_INPUT
    power_max_W: Number(gt=0) = DEFAULT_MACHINE.power_max_W
    speed_min_mm_s: Number(gt=0) = DEFAULT_MACHINE.speed_min_mm_s
    speed_max_mm_s: Number(gt=0) = DEFAULT_MACHINE.speed_max_mm_s

    @model_validator(mode="after")
    def _limits(self):
        try:   # min below max
            MachineLimits(power_min_W=DEFAULT_MACHINE.power_min_W, **self.model_dump())
        except InputError as exc:
            raise InputError(f"machine.{exc.field}", exc.value, exc.allowed) from None
        return self


class StudyCase(BaseModel):
    model_config = FINITE_INPUT
    material: str = "peek"
    spreading: SpreadingSection = Field(default_factory=SpreadingSection)
    sintering: SinteringSection = Field(default_factory=SinteringSection)
    machine: MachineSection = Field(default_factory=MachineSection)

    @classmethod
    def build(cls, data: dict) -> "StudyCase":
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            err = from_validation(exc, "study case ")
            if not err.field.startswith("study case"):   # raised by a section's check: name the case
                err = InputError(f"study case {err.field}", err.value, err.allowed, err.hint)
            raise err from None

    @classmethod
    def from_toml(cls, path) -> "StudyCase":
        return cls.build(read_toml(path, "CASE.toml"))


def spreading_case(case: StudyCase) -> dict:
    """The spreading runs' case fields: the section's, on the calibrated powder where it names a
    powder calibration file."""
    sp = case.spreading
    if not sp.powder_calibration:
        return sp.case
    what = "spreading.powder_calibration"
    return apply_powder_calibration(sp.case, read_json(sp.powder_calibration, what), case.material, what)


def check_study(case: StudyCase, workers: int | None = None) -> Material:
    """The whole case checked before the first run starts, every file it names included: the
    material, the spreading study (each run's case and cost, criteria, the speed to choose at),
    the calibration file, the poor layer, and the sintering sweep at every thickness stage 2 may
    run at (the design's and the fallback: mesh, points, optics, HAZ threshold).
    Returns the material stage 2 uses (with the calibration's optics)."""
    sp, si = case.spreading, case.sintering
    points = check_spreading_study(case.material, design=sp.design, seeds=sp.seeds, speeds_m_s=sp.speeds_m_s,
                                   thicknesses_mm=sp.thicknesses_mm, case=spreading_case(case), criteria=sp.criteria,
                                   choose_speed_m_s=sp.choose_speed_m_s, engine=sp.engine, lammps=sp.lammps,
                                   workers=workers)
    check_layer_region(sp.layer_region or None, study_cases(case.material, points, 1, spreading_case(case),
                                                         engine=sp.engine))
    if si.points is not None:       # the window of every stage-2 sweep is fitted to them
        check_window_points(check_points(si.points, "sintering.points"), "sintering.points", si.points)
    mat = load_material(case.material)
    if si.calibration:
        mat = apply_calibration(mat, read_json(si.calibration, "sintering.calibration"), "sintering.calibration")
    if si.poor_layer is not None and not any(abs(si.poor_layer[0] - u) < 1e-9 and abs(si.poor_layer[1] - t) < 1e-9
                                             for u, t in points):
        raise InputError("sintering.poor_layer", list(si.poor_layer),
                         f"must be a (speed_m_s, thickness_mm) point of the spreading design {points}")
    for t in sorted({t for _, t in points} | {si.fallback_layer_thickness_mm}):
        s = SinteringSettings(layer_thickness_m=t * 1e-3, mesh=si.mesh, haz_outer_C=si.haz_outer_C)
        try:
            check_sweep(mat, si.points, s)
        except InputError as exc:
            raise InputError(f"sintering (t = {t:g} mm) {exc.field}", exc.value, exc.allowed, exc.hint) from None
    return mat


#: what a study writes in its folder; on --overwrite the stores of its stages stay
STUDY_RESULTS = ("study.json", "report.html", "spreading", "sintering_*")
STUDY_KEEP = ("spreading/points", "spreading/runs", "spreading/bulk_density_*.json", "sintering_*/points")


@run_scope()   # the folders it claims stay locked while it runs
def run_study(case: StudyCase, out_dir="study-out", *, scheduler: str | None = "local",
              workers: int | None = None, progress: bool = True, overwrite: bool = False) -> dict:
    """Run both stages and write study.json + report.html into out_dir.

    The whole case is checked first (check_study).  out_dir belongs to one case
    (io.claim_out_dir): another case's folder is refused unless `overwrite`, which clears it
    but for the stages' stores (finished DEM runs and tracks, each keyed by its inputs).
    Returns the study document (study.json): plain data, the stages' records as their
    model_dump (the spreading window, the laser windows, the melt-pool rows)."""
    t0 = time.perf_counter()
    mat = check_study(case, workers)   # the whole case, before anything is written or run
    root, _ = claim_out_dir(out_dir, case_hash(case), overwrite=overwrite, results=STUDY_RESULTS,
                            keep=STUDY_KEEP, command="study")
    sp = case.spreading
    stage1 = run_spreading_study(case.material, design=sp.design, seeds=sp.seeds, speeds_m_s=sp.speeds_m_s,
                                 thicknesses_mm=sp.thicknesses_mm, case=spreading_case(case), criteria=sp.criteria,
                                 choose_speed_m_s=sp.choose_speed_m_s, out_dir=inside(root, "spreading"),
                                 scheduler=scheduler, workers=workers, progress=progress,
                                 engine=sp.engine, lammps=sp.lammps, overwrite=True,
                                 bulk_density_kg_m3=sp.bulk_density_kg_m3,
                                 bulk_density_settings=sp.bulk_density_settings,
                                 target_halfwidth_g_cm3=sp.target_halfwidth_g_cm3, max_seeds=sp.max_seeds,
                                 bootstrap_resamples=sp.bootstrap_resamples,
                                 layer_region=sp.layer_region or None)
    win1 = stage1.window
    notes = []
    stage2 = sintering_stage(case, mat, win1, stage1.rows, root, progress, notes,
                             reference=reference_density(case, stage1.bulk_density, mat.solid.density_kg_m3))
    study = {
        "software": f"pbfwindow {__version__}",
        "case": case.model_dump(),
        "material": mat.key,
        "spreading": {"window": win1.model_dump(), "rows": stage1.rows, "failed": stage1.failed,
                      "files": stage1.files, "wall_s": stage1.wall_s, "trends": stage1.trends,
                      "bulk_density": stage1.bulk_density.model_dump() if stage1.bulk_density else None,
                      "seeds_per_point": stage1.seeds_per_point},
        **stage2,
        "notes": notes,
        "wall_s": time.perf_counter() - t0,
    }
    study["files"] = {"report_html": str(write_report(study, inside(root, "report.html")))}
    study["files"]["study_json"] = str(write_json(inside(root, "study.json"), study))
    return study


#: Layers of one thickness whose porosities differ by less than this give the same stage-2 outcome.
SAME_POROSITY = 0.01

VARIANTS = {"relative": ("relative",), "measured": ("measured",), "tap": ("tap",),
            "both": ("relative", "measured"), "all": ("relative", "measured", "tap")}


BULK_DEM_SOURCE = ("rho_bulk,DEM, the poured-cup bulk density of the study's own spheres "
                   "(spreading.bulk_density), standing for the powder the optics were calibrated on")


def resolved_reference(case: StudyCase) -> str:
    """[sintering] reference with "auto" resolved: "tap" for a calibrated powder, else "dem_cup"."""
    ref = case.sintering.reference
    if ref == "auto":
        return "tap" if case.spreading.powder_calibration else "dem_cup"
    return ref


def reference_density(case: StudyCase, bulk: BulkDensityResult | None,
                      solid_density_kg_m3: float) -> tuple[float | None, str | None]:
    """rho_ref of the hand-off and where it comes from: the case's value; else, with reference
    "dem_cup" (or "auto" on an uncalibrated powder), stage 1's rho_bulk,DEM (simulated or given);
    else (None, None): the tap density (coupling.handoff).

    The layer is handed over as packing x stage 2's solid density, so a simulated cup is taken
    on the same basis, its packing x that density: a blend's cup weighs its fibres at their
    own density (PEEK/CF_30wt%: 0.735 g/cm3 against 0.676 for PEEK spheres at its packing),
    and a layer exactly as packed as the cup must get phi_ref whatever its species weigh."""
    sec, sp = case.sintering, case.spreading
    if sec.reference_density_kg_m3 is not None:
        return sec.reference_density_kg_m3, sec.reference_density_source
    if resolved_reference(case) == "tap":
        return None, None
    if bulk is not None:
        return bulk.packing_fraction * solid_density_kg_m3, (
            f"{BULK_DEM_SOURCE}: its packing {bulk.packing_fraction:.4f} x the solid density "
            f"{solid_density_kg_m3:.0f} kg/m3, the basis the layer is handed over on")
    if sp.bulk_density_kg_m3 not in (None, "simulate"):
        return float(sp.bulk_density_kg_m3), BULK_DEM_SOURCE + ", as given in the case"
    return None, None


def _variants(case: StudyCase, mat, packing_fraction: float | None,
              reference=(None, None)) -> tuple[list, dict | None]:
    """[(name, porosity, reason)] of the stage-2 beds and the hand-off record (None without a layer)."""
    if packing_fraction is None:
        return [("tap", mat.porosity, "no acceptable layer: the tap-density powder")], None
    rho_layer = float(packing_fraction) * mat.solid.density_kg_m3
    ho = hand_off(mat, rho_layer, *reference)
    what = {"relative": (ho.effective_porosity, "the layer relative to the state the optics were calibrated in: "
                         f"1 - (rho_layer / rho_ref)(1 - phi_ref), rho_ref = {ho.reference_density_kg_m3:.1f} "
                         f"kg/m3 ({ho.reference_density_source}), phi_ref = {ho.reference_porosity:.3f}"),
            "measured": (ho.layer_porosity, "the layer's own porosity 1 - rho_layer / rho_solid"),
            "tap": (mat.porosity, "the tap-density porosity of METHOD 1.3 (the calibration's bed)")}
    return [(n, *what[n]) for n in VARIANTS[case.sintering.porosity]], ho.model_dump()


def sintering_stage(case: StudyCase, mat, win1: SpreadingWindow, rows1: list[dict], root, progress: bool,
                    notes: list[str], reference=(None, None)) -> dict:
    """Stage 2 of a study on stage 1's result: the sweeps on the optimal layer (one per porosity
    variant), the mapped layers, and the recipe (searched over stage 1's other acceptable layers
    when the optimal one has none).  Returns the study document's stage-2 keys."""
    t_opt = win1.optimal_thickness_mm
    pf = win1.packing_fraction
    if t_opt is None:
        t_opt = case.sintering.fallback_layer_thickness_mm
        notes.append(f"No acceptable layer: {win1.reason}. The sintering stage ran at the fallback "
                     f"thickness {t_opt} mm with the tap-density porosity.")
        pf = None
    elif thin_end_note(win1):
        notes.append(thin_end_note(win1))
    variants, handoff = _variants(case, mat, pf, reference)
    stage2 = {}
    for name, porosity, why in variants:
        same = next((k for k, v in stage2.items() if abs(v["porosity"] - porosity) < 1e-12), None)
        if same is not None:   # e.g. relative = measured while rho_ref is the tap density
            stage2[name] = {**stage2[same], "porosity_reason": why, "same_as": same}
            continue
        s = SinteringSettings(layer_thickness_m=t_opt * 1e-3, mesh=case.sintering.mesh, porosity=porosity,
                              haz_outer_C=case.sintering.haz_outer_C)
        # e.g. no window at this thickness: reported with its melt pools, no crash
        stage2[name] = {"porosity": porosity, "porosity_reason": why,
                        **_sinter_or_report(mat, case, s, inside(root, f"sintering_{name}"), progress, None, None)}
        if "error" in stage2[name]:
            notes.append(f"Sintering ({name} porosity {porosity:.3f}): {stage2[name]['error']}")
    recipe = _recipe(case, mat, win1, stage2, variants[0][0], t_opt, root, progress, reference)
    dependence = (_speed_dependence(case, mat, recipe, stage2, root, progress, notes)
                  if case.sintering.speed_dependence else None)
    recipe = with_speed_dependence(recipe, dependence)
    hetero = {}
    if case.sintering.heterogeneous:
        hetero = _heterogeneous_stage(case, mat, rows1, win1, root, progress, notes, reference, done=stage2)
    return {"layer_thickness_mm": t_opt, "packing_fraction": pf, "handoff": handoff, "sintering": stage2,
            "recipe": recipe.model_dump(), "speed_dependence": dependence, "heterogeneous": hetero}


def _speed_dependence(case: StudyCase, mat, recipe: Recipe, stage2: dict, root, progress, notes) -> dict | None:
    """speed_dependence on the window the recipe comes from (None without a window)."""
    key = next((k for k, v in stage2.items() if k.startswith("recipe_")), recipe.bed)
    s2 = stage2.get(key) or {}
    if "window" not in s2 or recipe.layer is None:
        return None
    s = SinteringSettings(layer_thickness_m=recipe.layer.layer_thickness_mm * 1e-3, mesh=case.sintering.mesh,
                          porosity=s2["porosity"], haz_outer_C=case.sintering.haz_outer_C)
    try:
        sp = speed_dependence(mat, LaserWindow.model_validate(s2["window"]),
                              [MeltPoolRow.model_validate(r) for r in s2["rows"]], s, case.machine.model_dump(),
                              store_dir=inside(root, "speed_dependence_points"), progress=progress)
    except InputError as exc:
        notes.append(f"P and v apart at equal E_P: not run ({exc})")
        return None
    return sp.model_dump()


def _recipe(case: StudyCase, mat, win1: SpreadingWindow, stage2: dict, bed: str, t_opt: float, root,
            progress: bool, reference=(None, None)) -> Recipe:
    """The recipe from the default bed of the optimal layer, else the nearest printable layer."""
    layers = candidate_layers(win1, case.sintering.fallback_layer_thickness_mm)
    first = stage2[bed]
    machine = case.machine.model_dump()
    tried = [{"layer_thickness_mm": t_opt, "speed_m_s": layers[0].speed_m_s, "porosity": first["porosity"],
              "outcome": "printable" if printable(first) else plain_reason(first, t_opt)}]
    if printable(first) or not case.sintering.search_recipe:
        return make_recipe(first, layers[0], machine, bed, "the optimal layer of stage 1" if printable(first)
                           else tried[0]["outcome"], tried)
    for layer in layers[1:]:
        t = layer.layer_thickness_mm
        pf = layer.packing_fraction
        porosity = (_variants(case, mat, pf, reference)[0][0][1]) if pf is not None else mat.porosity
        twin = next((x for x in tried if abs(x["layer_thickness_mm"] - t) < 1e-9
                     and abs(x.get("porosity", -1.0) - porosity) < SAME_POROSITY), None)
        if twin is not None:   # the same thickness at (nearly) the same porosity: the same outcome
            tried.append({"layer_thickness_mm": t, "speed_m_s": layer.speed_m_s, "porosity": porosity,
                          "outcome": f"as at u = {twin['speed_m_s']:g} m/s (porosity within {SAME_POROSITY:g})"})
            continue
        s = SinteringSettings(layer_thickness_m=t * 1e-3, mesh=case.sintering.mesh, porosity=porosity,
                              haz_outer_C=case.sintering.haz_outer_C)
        tag = f"t{t:g}mm_u{layer.speed_m_s:g}" if layer.speed_m_s is not None else f"t{t:g}mm"
        s2 = {"porosity": porosity, **_sinter_or_report(mat, case, s, inside(root, f"sintering_recipe_{tag}"),
                                                        progress, None, None)}
        ok = printable(s2)
        tried.append({"layer_thickness_mm": t, "speed_m_s": layer.speed_m_s, "porosity": porosity,
                      "outcome": "printable" if ok else plain_reason(s2, t)})
        if ok:
            stage2[f"recipe_{tag}"] = s2
            return make_recipe(s2, layer, machine, bed, f"nearest printable layer: the optimal layer has none "
                               f"({tried[0]['outcome']})", tried)
    why = (f"No layer of stage 1 gives both a contour and an interior point within the machine limits on the {bed} "
           f"bed ({len(tried)} tried, listed below); on the optimal layer: {tried[0]['outcome']}")
    # the nearest feasible: the optimal layer on another of the stage-2 beds, said as such
    for name, s2 in stage2.items():
        if name != bed and not name.startswith("recipe_") and printable(s2):
            return make_recipe(s2, layers[0], machine, name, f"{why}. Nearest feasible: the optimal layer on the "
                               f"{name} bed (porosity {s2['porosity']:.3f}: {s2.get('porosity_reason', '')})",
                               tried, found=False)
    return make_recipe(first, layers[0], machine, bed, why, tried)


def pick_layers(rows: list[dict], window: SpreadingWindow | dict,
                poor: tuple[float, float] | None = None) -> dict:
    """The spread layers to sinter as mapped beds: {"optimal": row, "poor": row} (seed 0 first),
    each row with `picked`, why it was taken.

    optimal: the optimal (speed, thickness) of the spreading window (absent if none);
    poor: the given (speed, thickness), else the least dense point stage 1 rejected (mean
    density over its seeds), else the least dense point less dense than the optimal one: a
    poor layer, never the optimal layer again (absent when stage 1 has none).
    """
    def at(u, t):
        hits = [r for r in rows if abs(r["speed_m_s"] - u) < 1e-9 and abs(r["layer_thickness_mm"] - t) < 1e-9]
        return min(hits, key=lambda r: r["seed"]) if hits else None

    window = window if isinstance(window, SpreadingWindow) else SpreadingWindow.model_validate(window)
    out = {}
    opt = None
    if window.optimal_thickness_mm is not None:
        opt = (window.speed_m_s, window.optimal_thickness_mm)
        r = at(*opt)
        if r is not None:
            out["optimal"] = dict(r, picked=f"the optimal layer of stage 1 (the smallest acceptable thickness at "
                                            f"u = {opt[0]:g} m/s)")
    if poor is not None:
        r = at(float(poor[0]), float(poor[1]))
        if r is None:
            raise InputError("sintering.poor_layer", list(poor), "is not a (speed_m_s, thickness_mm) point of "
                             "the spreading study")
        out["poor"] = dict(r, picked="the case's poor_layer")
        return out
    others = [p for p in window.points
              if opt is None or not (abs(p["speed_m_s"] - opt[0]) < 1e-9 and abs(p["layer_thickness_mm"] - opt[1]) < 1e-9)]
    rejected = [p for p in others if not p.get("acceptable", False)]
    rho_opt = window.density_mean_g_cm3
    looser = [p for p in others if rho_opt is not None and p["density_mean_g_cm3_mean"] < rho_opt]
    pool, why = ((rejected, "the least dense layer stage 1 rejected") if rejected else
                 (looser, "the least dense layer of stage 1, less dense than the optimal one"))
    if pool:
        p = min(pool, key=lambda p: p["density_mean_g_cm3_mean"])
        r = at(p["speed_m_s"], p["layer_thickness_mm"])
        if r is not None:
            out["poor"] = dict(r, picked=f"{why} ({p['density_mean_g_cm3_mean']:.3f} g/cm3, mean over its seeds)")
    return out


def _along_track_variation(rows: list[dict]) -> dict:
    """The melt pool's variation along the track, averaged over the sweep: mean depth and width
    SD, mean shares of the track not fused through (d < t) and over-sintered (d > 2 t)."""
    keys = ("depth_sd_mm", "width_sd_mm", "lack_of_fusion_fraction", "over_sintering_fraction")
    return {f"mean_{k}": float(np.mean([float(r[k]) for r in rows])) for k in keys if rows and k in rows[0]}


def _sinter_or_report(mat, case: StudyCase, settings, out_dir, progress, layer_state, smoothing_m,
                      solid_fraction_scale: float = 1.0) -> dict:
    """One sintering sweep: {window, rows, wall_s, files}, or {error, rows} when no window exists.

    layer_state: a spread layer's particle state, mapped onto every track's mesh; None: the
    homogeneous bed."""
    run = dict(points=case.sintering.points, settings=settings, out_dir=out_dir,
               machine=case.machine.model_dump(), scheduler=None, progress=progress, overwrite=True)
    try:
        if layer_state is None:
            res = run_sinter(mat, **run)
        else:
            res = sinter_on_layer(mat, layer_state, smoothing_m=smoothing_m,
                                  solid_fraction_scale=solid_fraction_scale, **run)
        return {"window": res.window.model_dump(), "rows": [r.model_dump() for r in res.rows],
                "wall_s": res.wall_s, "files": {k: str(v) for k, v in res.files.items()}}
    except NoWindow as exc:   # no window on this bed: keep its melt pools, say why
        csv = Path(out_dir) / "melt_pools.csv"
        return {"error": str(exc), "rows": read_csv(csv, ["power_W", "speed_mm_s"]) if csv.is_file() else []}


def _heterogeneous_stage(case: StudyCase, mat, rows, win1, root, progress, notes, reference=(None, None),
                         done: dict | None = None) -> dict:
    """Sinter sweeps on the mapped spread layers (optimal and poor), each with its own window and
    the homogeneous bed of its thickness and porosity beside it (taken from `done`, the stage-2
    sweeps already run, where one is that very bed: the optimal layer's, with one seed)."""
    out = {}
    sm = None if case.sintering.smoothing_mm is None else case.sintering.smoothing_mm * 1e-3
    picked = pick_layers(rows, win1, case.sintering.poor_layer)
    if "poor" not in picked:
        notes.append("No poor layer was sintered as a mapped bed: stage 1 rejected no layer and has none less "
                     "dense than the optimal one.")
    for name, r in picked.items():
        state = Path(r["run_dir"]) / "layer.npz"
        layer = {"speed_m_s": r["speed_m_s"], "layer_thickness_mm": r["layer_thickness_mm"], "seed": r["seed"],
                 "picked": r["picked"],
                 "packing_fraction": r["packing_fraction"], "density_mean_g_cm3": r["density_mean_g_cm3"],
                 "density_sd_g_cm3": r["density_sd_g_cm3"], "state": str(state)}
        # the layer's own mean, handed over as the optimal layer is: only heterogeneity differs
        ho = hand_off(mat, float(r["packing_fraction"]) * mat.solid.density_kg_m3, *reference)
        porosity, scale = ho.effective_porosity, ho.solid_fraction_scale
        s = SinteringSettings(layer_thickness_m=r["layer_thickness_mm"] * 1e-3, mesh=case.sintering.mesh,
                           porosity=porosity, haz_outer_C=case.sintering.haz_outer_C)
        entry = {"layer": layer, "porosity": porosity, "handoff": ho.model_dump(),
                 **_sinter_or_report(mat, case, s, inside(root, f"sintering_layer_{name}"), progress, state, sm,
                                     scale)}
        if "error" in entry:
            notes.append(f"Mapped {name} layer (u = {r['speed_m_s']:g} m/s, "
                         f"t = {r['layer_thickness_mm']:g} mm): {entry['error']}")
        # the reference it is compared with, side by side: the homogeneous bed of its thickness and porosity
        same = next((k for k, v in (done or {}).items() if "window" in v and "same_as" not in v
                     and abs(v["porosity"] - porosity) < 1e-12
                     and abs(v["window"]["layer_thickness_mm"] - r["layer_thickness_mm"]) < 1e-9), None)
        entry["homogeneous"] = (dict({k: done[same][k] for k in ("window", "rows", "wall_s", "files")}, same_as=same)
                                if same is not None else
                                _sinter_or_report(mat, case, s, inside(root, f"sintering_layer_{name}_homogeneous"),
                                                  progress, None, None))
        entry["along_track_variation"] = _along_track_variation(entry["rows"])
        out[name] = entry
    return out
