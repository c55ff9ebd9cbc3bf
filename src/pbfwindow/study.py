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
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import __version__
from .errors import InputError, from_validation
from .io import read_toml


class SpreadingSection(BaseModel):
    model_config = ConfigDict(extra="forbid")
    design: Literal["speed", "thickness", "both", "grid"] = "thickness"
    seeds: int = Field(3, ge=1, le=100)
    speeds_m_s: Optional[list[float]] = None
    thicknesses_mm: Optional[list[float]] = None
    choose_speed_m_s: Optional[float] = None
    case: dict = Field(default_factory=dict)       # SpreadCase fields (bed, particles, ...)
    criteria: dict = Field(default_factory=dict)   # spreading_window.WindowCriteria fields


class SinteringSection(BaseModel):
    model_config = ConfigDict(extra="forbid")
    points: Optional[list[tuple[float, float]]] = None   # (power_W, speed_mm_s)
    mesh: str = "reference"
    porosity: Literal["measured", "tap", "both"] = "measured"
    calibration: Optional[str] = None
    fallback_layer_thickness_mm: float = Field(0.13, gt=0)
    haz_outer_C: Optional[float] = None


class MachineSection(BaseModel):
    model_config = ConfigDict(extra="forbid")
    power_max_W: float = Field(50.0, gt=0)
    speed_min_mm_s: float = Field(500.0, gt=0)
    speed_max_mm_s: float = Field(5000.0, gt=0)


class StudyCase(BaseModel):
    model_config = ConfigDict(extra="forbid")
    material: str = "peek"
    spreading: SpreadingSection = Field(default_factory=SpreadingSection)
    sintering: SinteringSection = Field(default_factory=SinteringSection)
    machine: MachineSection = Field(default_factory=MachineSection)

    @classmethod
    def build(cls, data: dict) -> "StudyCase":
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise from_validation(exc, "study case") from None

    @classmethod
    def from_toml(cls, path) -> "StudyCase":
        return cls.build(read_toml(path, "CASE.toml"))


def run_study(case: StudyCase, out_dir="study-out", *, scheduler: str | None = "local",
              workers: int | None = None, progress: bool = True) -> dict:
    """Run both stages and write study.json + report.html into out_dir."""
    from .calibration import apply_calibration
    from .io import inside, out_dir as _out, read_json, write_json
    from .materials import load_material
    from .sinter import SinterSettings, run_sinter
    from .spreading_study import run_spreading_study

    t0 = time.perf_counter()
    root = _out(out_dir)
    mat = load_material(case.material)
    sp = case.spreading
    stage1 = run_spreading_study(case.material, design=sp.design, seeds=sp.seeds, speeds_m_s=sp.speeds_m_s,
                                 thicknesses_mm=sp.thicknesses_mm, case=sp.case, criteria=sp.criteria,
                                 choose_speed_m_s=sp.choose_speed_m_s, out_dir=inside(root, "spreading"),
                                 scheduler=scheduler, workers=workers, progress=progress)
    win1 = stage1["window"]
    notes = []
    t_opt = win1.get("optimal_thickness_mm")
    pf = win1.get("packing_fraction")
    if t_opt is None:
        t_opt = case.sintering.fallback_layer_thickness_mm
        notes.append(f"No acceptable layer: {win1.get('reason')}. The sintering stage ran at the fallback "
                     f"thickness {t_opt} mm with the tap-density porosity.")
        pf = None
    if case.sintering.calibration:
        mat = apply_calibration(mat, read_json(case.sintering.calibration, "sintering.calibration"))
    variants = []
    if pf is not None and case.sintering.porosity in ("measured", "both"):
        variants.append(("measured", 1.0 - float(pf)))
    if pf is None or case.sintering.porosity in ("tap", "both"):
        variants.append(("tap", mat.porosity))
    machine = case.machine.model_dump()
    stage2 = {}
    for name, porosity in variants:
        s = SinterSettings(layer_thickness_m=t_opt * 1e-3, mesh=case.sintering.mesh, porosity=porosity,
                           haz_outer_C=case.sintering.haz_outer_C)
        try:
            res = run_sinter(mat, points=case.sintering.points, settings=s,
                             out_dir=inside(root, f"sintering_{name}"), machine=machine,
                             scheduler=None, progress=progress)
            stage2[name] = {"porosity": porosity, "window": res["window"], "rows": res["rows"],
                            "files": {k: str(v) for k, v in res["files"].items()}, "wall_s": res["wall_s"]}
        except InputError as exc:  # e.g. no window at this thickness: report it, do not crash
            stage2[name] = {"porosity": porosity, "error": str(exc)}
            notes.append(f"Sintering ({name} porosity {porosity:.3f}): {exc}")
    study = {
        "software": f"pbfwindow {__version__}",
        "case": case.model_dump(),
        "material": mat.key,
        "spreading": {"window": win1, "rows": stage1["rows"], "failed": stage1["failed"],
                      "files": stage1["files"], "wall_s": stage1["wall_s"]},
        "layer_thickness_mm": t_opt,
        "packing_fraction": pf,
        "sintering": stage2,
        "notes": notes,
        "wall_s": time.perf_counter() - t0,
    }
    from .report import write_report
    study["files"] = {"report_html": str(write_report(study, inside(root, "report.html")))}
    study["files"]["study_json"] = str(write_json(inside(root, "study.json"), study))
    return study
