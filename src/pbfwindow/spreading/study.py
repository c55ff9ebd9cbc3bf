"""The spreading study of METHOD 2.2: roller speed x layer thickness, several seeds.

Each (material, speed, thickness, seed) is one independent DEM spreading run
followed by the layer analysis; the runs go through `pbfwindow.sweep` (Dask
LocalCluster by default, one numba thread per worker, or an existing cluster),
each finished run is stored at once and a rerun resumes.  The rows feed the
spreading window (`pbfwindow.spreading.window`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numba
from pydantic import BaseModel

from ..errors import InputError, require_range
from ..io import case_hash, claim_out_dir, inside, read_json, write_csv
from ..materials import load_material
from ..particles import ParticleState
from ..sweep import PointFailed, PointsFailed, check_workers, run_points
from . import dem
from .dem import SpreadCase
from .dem.engine import BlowUpError
from .lammps.detect import find_lammps
from .lammps.run import LammpsRunError
from .lammps.spread import spread_lammps
from .layer import analyze_layer
from .window import SpreadingWindow, make_criteria

#: METHOD 2.2: the reference design.
SPEEDS_M_S = (0.1, 0.2, 0.3, 0.4, 0.5)
THICKNESSES_MM = (0.10, 0.11, 0.12, 0.13, 0.14, 0.15)
SPEED_STUDY_THICKNESS_MM = 0.12
THICKNESS_STUDY_SPEED_M_S = 0.2
#: pile = this x tap-density powder for the layer (unless the case sets the powder)
DEFAULT_DOSE_FACTOR = 1.5
#: the study's bed (SpreadCase fields, each overridable by the case): 1.2 x 0.3 mm
#: (25.7 x 6.4 D50 of PEEK) keeps one run at minutes on one core, so the METHOD
#: design x 3 seeds fits in an hour on 2 cores; a wider bed goes to LAMMPS
STUDY_BED = {"bed_length_m": 1.2e-3, "bed_width_m": 0.3e-3, "settle_time_s": 0.5e-3,
             "final_settle_time_s": 0.1e-3, "snapshots": 0}
#: the study's DEM shear modulus ceiling: a material whose [dem] modulus is higher runs the
#: study at this one.  The layer converged in G (PEEK, t = 0.12 mm, u = 0.2 m/s, 3 seeds on
#: the study bed: density 0.538 +- 0.018 g/cm3 at 3e7 Pa against 0.538 +- 0.004 at 1e8,
#: packing 0.414 vs 0.414, Sq 32.4 vs 31.8 um, docs/dem.md), and dt ~ G^-1/2 makes it 1.8x cheaper
STUDY_SHEAR_MODULUS_PA = 3e7
#: blends: fibres coarse-grained 3x (docs/dem.md: a physical 30 wt% blend costs ~100x
#: PEEK, c = 3 about 2x on the study bed); SpreadCase itself stays physical (c = 1)
STUDY_FIBRE_COARSE_GRAIN = 3.0
#: bumped when the layer metrics change: stored rows are re-analysed, DEM is not rerun
LAYER_ANALYSIS_VERSION = 2
#: seeds per point of a study
MAX_SEEDS = 100
#: a run that blows up is retried this many times, each at half the time step
BLOWUP_RETRIES = 2

#: what a spreading study writes in its folder besides its point store and runs
STUDY_RESULTS = ("spreading.csv", "spreading_window.json", "spreading_*.png")

ROW_COLUMNS = ["material", "speed_m_s", "layer_thickness_mm", "seed", "density_mean_g_cm3",
               "density_sd_g_cm3", "packing_fraction", "surface_sq_um", "bare_fraction",
               "bare_patch_fraction", "particles", "wall_s", "time_step_s"]


def design_points(design: str = "thickness", speeds_m_s=None, thicknesses_mm=None) -> list[tuple[float, float]]:
    """(speed m/s, thickness mm) pairs of the speed study, the thickness study, both, or the grid."""
    speeds = tuple(speeds_m_s) if speeds_m_s else SPEEDS_M_S
    thick = tuple(thicknesses_mm) if thicknesses_mm else THICKNESSES_MM
    for u in speeds:
        require_range("speed_m_s", u, 0.01, 5.0)
    for t in thick:
        require_range("layer_thickness_mm", t, 0.01, 2.0)
    if design == "speed":
        t0 = SPEED_STUDY_THICKNESS_MM if not thicknesses_mm else thick[0]
        return [(u, t0) for u in speeds]
    if design == "thickness":
        u0 = THICKNESS_STUDY_SPEED_M_S if not speeds_m_s else speeds[0]
        return [(u0, t) for t in thick]
    if design == "both":
        pts = design_points("speed", speeds_m_s, None) + design_points("thickness", None, thicknesses_mm)
        return sorted(set(pts))
    if design == "grid":
        return [(u, t) for u in speeds for t in thick]
    raise InputError("--design", design, "must be one of speed, thickness, both, grid")


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker
        get_worker()
        return True
    except Exception:
        return False


def spread_and_analyze(task: dict) -> dict:
    """One study point: DEM spread -> layer analysis -> a spreading.csv row (plain data)."""
    if _in_dask_worker():  # one numba thread per Dask worker: workers = cores
        numba.set_num_threads(max(1, int(task.get("threads", 1))))
    t0 = time.perf_counter()
    if task.get("engine", "builtin") == "lammps":
        case, res = _spread_lammps(task)
        return _row(res["layer"], res["summary"], case, t0, task["run_dir"], 0)
    errors = []
    for attempt in range(BLOWUP_RETRIES + 1):
        # a blow-up (a particle wedged between roller and base at too coarse a step) is
        # retried from scratch at half the time step, then reported
        c = dict(task["case"])
        c["time_step_safety"] = c.get("time_step_safety", SpreadCase.model_fields["time_step_safety"].default) \
            / 2 ** attempt
        case = SpreadCase.build(**c)
        run_dir = task["run_dir"] if attempt == 0 else f"{task['run_dir']}_dt{2 ** attempt}"
        try:
            res = dem.spread(case, run_dir, resume=True, overwrite=True, progress=False)
            break
        except BlowUpError as exc:
            errors.append(f"safety {case.time_step_safety:g}: {exc}")
    else:
        raise PointFailed(f"u = {case.speed_m_s} m/s, t = {case.layer_thickness_m * 1e3:g} mm, "
                          f"seed {case.seed}: " + "; ".join(errors)) from None
    return _row(res.layer, res.summary, case, t0, run_dir, attempt)


def _spread_lammps(task: dict):
    """One point on LAMMPS (pbfwindow.spreading.lammps): the same case, the same layer state."""
    case = SpreadCase.build(**task["case"])
    lmp = dict(task.get("lammps") or {})
    try:
        res = spread_lammps(case, task["run_dir"], ranks=int(lmp.get("ranks", 1)), launcher=lmp.get("launcher"),
                            executable=lmp.get("executable"), timeout_s=lmp.get("timeout_s"), overwrite=True)
    except LammpsRunError as exc:   # a failed or killed run: reported, the other points go on
        raise PointFailed(f"LAMMPS, u = {case.speed_m_s} m/s, t = {case.layer_thickness_m * 1e3:g} mm, "
                          f"seed {case.seed}: {exc}") from None
    return case, res


def layer_metrics(layer, material: str) -> dict:
    """The layer-quality columns of a spreading.csv row."""
    d = analyze_layer(layer, load_material(material)).to_dict()
    surf = d["surface"]
    return {"density_mean_g_cm3": d["density_mean_g_cm3"], "density_sd_g_cm3": d["density_sd_g_cm3"],
            "packing_fraction": d["packing_fraction"], "surface_sq_um": surf["sq_um"],
            "bare_fraction": surf["bare_fraction"], "bare_patch_fraction": surf["bare_patch_fraction"],
            "analysis_version": LAYER_ANALYSIS_VERSION}


def current_row(row: dict) -> dict:
    """A stored row with its layer metrics redone from layer.npz if an older analysis made them.

    The DEM run is what is expensive and what the point store keeps; the analysis
    is cheap, so a changed analysis never reruns DEM.
    """
    if row.get("analysis_version") == LAYER_ANALYSIS_VERSION:
        return row
    run = Path(row["run_dir"])
    layer = ParticleState.load(run / "layer.npz")
    out = dict(row, **layer_metrics(layer, row["material"]))
    if "time_step_s" not in out:   # rows stored before the column existed
        out["time_step_s"] = float(read_json(run / "summary.json")["time_step_s"])
    return out


def _row(layer, summary: dict, case, t0: float, run_dir, retries: int) -> dict:
    """The spreading.csv row of a finished run (plain data)."""
    return {"material": case.material, "speed_m_s": case.speed_m_s,
            "layer_thickness_mm": case.layer_thickness_m * 1e3, "seed": case.seed,
            **layer_metrics(layer, case.material),
            "particles": int(summary["particles"]),
            "wall_s": time.perf_counter() - t0, "run_dir": str(run_dir),
            "time_step_s": float(summary["time_step_s"]), "retries": retries,
            "engine": summary.get("engine", "builtin"), "particles_lost": int(summary.get("particles_lost", 0))}


def study_tasks(material: str, points, seeds: int, case: dict | None, root, *, engine: str = "builtin",
                lammps: dict | None = None) -> list[dict]:
    """The sweep's tasks: one validated SpreadCase (plain dict) and run folder per point and seed.

    material: a built-in key or a TOML path, passed to every run as given.
    The user's case fields win; the study fills in its bed (STUDY_BED), a dosed pile
    and, for blends, the fibre coarse-graining.
    """
    mat = load_material(material)
    tasks = []
    for c in study_cases(material, points, seeds, case):
        u, t, seed = c["speed_m_s"], c["layer_thickness_m"] * 1e3, c["seed"]
        task = {"case": c, "run_dir": str(inside(root, f"runs/{mat.key}_u{u:g}_t{t:g}_s{seed}")), "threads": 1}
        if engine == "lammps":   # part of the point's hash: the engines' layers are stored apart
            task.update(engine="lammps", lammps=dict(lammps or {}))
        tasks.append(task)
    return tasks


def study_cases(material: str, points, seeds: int, case: dict | None) -> list[dict]:
    """The SpreadCase (plain dict) of every point and seed, each validated and its cost (time
    steps) bounded before any run starts.  The user's case fields win; the study fills in its bed
    (STUDY_BED), a dosed pile and, for blends, the fibre coarse-graining."""
    mat = load_material(material)
    base = dict(case or {})
    base.pop("seed", None)
    for k, v in STUDY_BED.items():
        base.setdefault(k, v)
    if any(sp.get("shape") == "fibre" for sp in (mat.dem or {}).get("species", [])):
        base.setdefault("fibre_coarse_grain", STUDY_FIBRE_COARSE_GRAIN)
    if not {"particles", "powder_mass_kg", "dose_factor"} & set(base):
        base["dose_factor"] = DEFAULT_DOSE_FACTOR
    if base.get("shear_modulus_Pa") is None and \
            dem.params.load_dem(material).shear_modulus_Pa > STUDY_SHEAR_MODULUS_PA:
        base["shear_modulus_Pa"] = STUDY_SHEAR_MODULUS_PA
    material = str(material)
    cases = []
    for u, t in points:
        for s in range(int(seeds)):
            c = dict(base, material=material, speed_m_s=float(u), layer_thickness_m=float(t) * 1e-3, seed=int(s))
            try:
                dem.check_cost(SpreadCase.build(**c))
            except InputError as exc:
                raise InputError(f"spreading run u = {u:g} m/s, t = {t:g} mm: {exc.field}", exc.value,
                                 exc.allowed) from None
            cases.append(c)
    return cases


def check_spreading_study(material: str, *, design: str, seeds: int, speeds_m_s, thicknesses_mm,
                          case: dict | None, criteria: dict | None, choose_speed_m_s, engine: str,
                          lammps: dict | None, workers: int | None) -> list[tuple[float, float]]:
    """Everything the spreading study needs, checked before its first run: the material, the
    engine (and LAMMPS), the seeds, the workers, the design, every run's case and cost, the
    criteria and the speed to choose at.  Returns the design points."""
    load_material(material)
    if engine not in ("builtin", "lammps"):
        raise InputError("--engine", engine, "must be builtin or lammps")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS:
        raise InputError("--seeds", seeds, f"must be an integer in [1, {MAX_SEEDS}]")
    check_workers(workers)
    points = design_points(design, speeds_m_s, thicknesses_mm)
    make_criteria(criteria)
    if choose_speed_m_s is not None:
        speeds = sorted({u for u, _ in points})
        if not any(abs(float(choose_speed_m_s) - u) <= 1e-9 for u in speeds):
            raise InputError("choose_speed_m_s", choose_speed_m_s, f"must be one of the design's speeds {speeds}")
    study_cases(material, points, seeds, case)
    if engine == "lammps":
        find_lammps((lammps or {}).get("executable"))   # a clear message before any point starts
    return points


class SpreadingStudyRun(BaseModel):
    """The spreading study's result: the spreading.csv rows of the finished runs, the
    spreading window, the failed runs ({case, error}), the files written, the wall
    time and how many runs came from the store."""

    rows: list[dict[str, Any]]
    window: SpreadingWindow
    failed: list[dict[str, Any]] = []
    files: dict[str, str] = {}
    wall_s: float
    reused: int = 0


def run_spreading_study(material: str = "peek", *, design: str = "both", seeds: int = 3,
                        speeds_m_s=None, thicknesses_mm=None, case: dict | None = None,
                        criteria: dict | None = None, choose_speed_m_s: float | None = None,
                        out_dir="spreading-out", scheduler: str | None = "local",
                        workers: int | None = None, progress: bool = True, engine: str = "builtin",
                        lammps: dict | None = None, overwrite: bool = False) -> SpreadingStudyRun:
    """Run the study and write spreading.csv, the plots and spreading_window.json.

    engine "lammps" spreads every point on LAMMPS (`lammps`: ranks, launcher, executable,
    timeout_s); the built-in factory still makes and settles each pile.  out_dir belongs to
    one study (io.claim_out_dir): another study's results are refused unless `overwrite`,
    which clears them (the point store and the runs, each keyed by its case, stay).
    """
    points = check_spreading_study(material, design=design, seeds=seeds, speeds_m_s=speeds_m_s,
                                   thicknesses_mm=thicknesses_mm, case=case, criteria=criteria,
                                   choose_speed_m_s=choose_speed_m_s, engine=engine, lammps=lammps,
                                   workers=workers)
    mat = load_material(material)
    chash = case_hash({"cases": study_cases(material, points, seeds, case), "criteria": criteria,
                       "choose_speed_m_s": choose_speed_m_s, "engine": engine, "lammps": lammps})
    root, _ = claim_out_dir(out_dir, chash, overwrite=overwrite, results=STUDY_RESULTS, keep=("points", "runs"),
                            command="spreading-study")
    tasks = study_tasks(material, points, seeds, case, root, engine=engine, lammps=lammps)
    t0 = time.perf_counter()
    out = run_points(spread_and_analyze, tasks, inside(root, "points"), scheduler=scheduler,
                     workers=workers, progress=progress, desc=f"spreading {mat.key}")
    rows = [current_row(r) for r in out.results if r is not None]
    failed = [{"case": t["case"], "error": e} for t, e in out.failed]
    if not rows:
        t, err = out.failed[0]
        raise PointsFailed("spreading study", f"{len(out.failed)} of {len(tasks)} runs",
                           f"every run failed; the first (u = {t['case']['speed_m_s']:g} m/s, "
                           f"t = {t['case']['layer_thickness_m'] * 1e3:g} mm, seed {t['case']['seed']}): {err}")
    files = {"spreading_csv": str(write_csv(inside(root, "spreading.csv"), ROW_COLUMNS,
                                           [[r[c] for c in ROW_COLUMNS] for r in rows]))}
    from .plots import write_window_report   # matplotlib: imported when the plots are drawn
    files.update(write_window_report(rows, root, criteria, speed_m_s=choose_speed_m_s,
                                     material_models={mat.key: mat}))
    window = SpreadingWindow.model_validate(read_json(files["json"]))
    return SpreadingStudyRun(rows=rows, window=window, failed=failed, files=files,
                             wall_s=time.perf_counter() - t0, reused=out.reused)
