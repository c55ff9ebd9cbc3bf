"""The spreading study of METHOD 2.2: roller speed x layer thickness, several seeds.

Each (material, speed, thickness, seed) is one independent DEM spreading run
followed by the layer analysis; the runs go through `pbfwindow.sweep` (Dask
LocalCluster by default, one numba thread per worker, or an existing cluster),
each finished run is stored at once and a rerun resumes.  The rows feed the
spreading window (`pbfwindow.spreading.window`).
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, Literal, Optional

import numba
from pydantic import BaseModel, ValidationError
from tqdm.auto import tqdm

from ..errors import InputError, from_validation, require_range
from ..io import case_hash, claim_out_dir, inside, read_json, run_scope, write_csv, write_json
from ..limits import MAX_SEEDS   # seeds per point of a study
from ..materials import load_material
from ..particles import ParticleState
from ..schema import FINITE_INPUT, Number, check_layer_thickness_mm
from ..sweep import PointFailed, PointsFailed, check_workers, point_key, run_points
from . import dem
from .dem import SpreadCase
from .dem.cost import pile_spheres
from .dem.engine import BlowUpError
from .dem.powder import species_psds
from .dem.scenario import phase_steps, planned_time_step
from .engines import BuiltinEngine, RunFailed, SpreadEngine, spread_engine
from ..stats import seeds_to_add
from .bulk_density import BulkDensityResult, BulkDensitySettings, plot_packing_profile, simulated_bulk_density
from .layer import analyze_layer, packing_profile, packing_profile_z
from .layer.quality import measured_span
from .window import SpreadingWindow, make_criteria, spreading_rows

#: METHOD 2.2: the reference design.
SPEEDS_M_S = (0.1, 0.2, 0.3, 0.4, 0.5)
THICKNESSES_MM = (0.10, 0.11, 0.12, 0.13, 0.14, 0.15)
SPEED_STUDY_THICKNESS_MM = 0.12
THICKNESS_STUDY_SPEED_M_S = 0.2
#: pile = this x tap-density powder for the layer (unless the case sets the powder)
DEFAULT_DOSE_FACTOR = 1.5
#: the study's bed (SpreadCase fields, each overridable by the case): 1.2 x 0.3 mm
#: (25.7 x 6.4 D50 of PEEK) keeps one run at minutes on one core; a wider bed goes to
#: LAMMPS.  The roller pushes a steady pile of 3 mm of dose: the heap keeps its size along
#: the bed, on the plateau where a bigger heap no longer changes the layer (docs/study.md:
#: packing 0.49 / 0.50 / 0.51 under 2 / 3 / 4 mm of dose, against 0.18 under 0.5 mm), and
#: the layer does not depend on how long the bed is (2.4 mm: the same packing)
STUDY_BED = {"bed_length_m": 1.2e-3, "bed_width_m": 0.3e-3, "settle_time_s": 0.5e-3,
             "final_settle_time_s": 0.1e-3, "snapshots": 0, "steady_pile_m": 3e-3}
#: the study's DEM shear modulus ceiling: a material whose [dem] modulus is higher runs the
#: study at this one.  The layer converged in G (PEEK, study bed, 3 seeds, docs/dem.md): at
#: t 0.12 mm, u 0.2 m/s packing 0.413 / 0.413 / 0.414 at 1e7 / 3e7 / 1e8 Pa; at t 0.10 mm,
#: u 0.5 m/s 0.421 +- 0.052 (1e7) vs 0.427 +- 0.028 (3e7); at t 0.15 mm, u 0.1 m/s 0.411 +- 0.026
#: vs 0.411 +- 0.018; and dt ~ G^-1/2 makes 1e7 1.7x cheaper than 3e7
STUDY_SHEAR_MODULUS_PA = 1e7
#: blends: fibres coarse-grained 3x (docs/dem.md: a physical 30 wt% blend costs ~100x
#: PEEK, c = 3 about 2x on the study bed); SpreadCase itself stays physical (c = 1)
STUDY_FIBRE_COARSE_GRAIN = 3.0
#: bumped when the layer metrics change: stored rows are re-analysed, DEM is not rerun
LAYER_ANALYSIS_VERSION = 2


class LayerRegion(BaseModel):
    """The central stable region the study measures every layer on (layer.central_region):
    the spread shrunk by margin_fraction of its length at each end, and at the start by at
    least run_in_m, the roller's run-in (where the packing along x is still rising).

    The defaults are the study's: the packing along x rises from 0.35-0.40 at the start to
    its level by x = 0.6 mm at all 10 PEEK points (study bed, steady pile;
    spreading_profile_x.png), and stays there to the end on a 2.4 mm bed but for the last
    0.1-0.2 mm, where the roller stops."""

    model_config = FINITE_INPUT
    margin_fraction: Number(ge=0, lt=0.5) = 0.1
    run_in_m: Number(ge=0, le=0.2) = 0.6e-3


#: the study's region (SpreadingSection / run_spreading_study `layer_region` override its fields)
STUDY_LAYER_REGION = LayerRegion()
#: bins of the packing profile along x (spreading_profile_x.csv / .png)
PROFILE_BINS = 10
#: slices of the packing profile in depth over the measured region (spreading_profile_z.csv / .png)
PROFILE_Z_SLICES = 10
#: a run that blows up is retried this many times, each at half the time step
BLOWUP_RETRIES = 2

#: what a spreading study writes in its folder besides its point store and runs
STUDY_RESULTS = ("spreading.csv", "spreading_failed.csv", "spreading_profile_x.csv", "spreading_profile_z.csv", "spreading_window.json", "spreading_*.png", "trends.json",
                 "bulk_density_*.png")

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
        check_layer_thickness_mm("layer_thickness_mm", t)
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
    engine = spread_engine(task.get("engine", "builtin"), task.get("lammps"))
    res, case, run_dir, attempt = spread_retrying(task["case"], task["run_dir"], engine,
                                                  progress_file=task["run_dir"] + PROGRESS_SUFFIX)
    return _row(res.layer, res.summary, case, t0, run_dir, attempt)


def spread_retrying(case: dict, run_dir, engine: SpreadEngine = BuiltinEngine(), progress_file=None
                    ) -> tuple[dem.SpreadResult, SpreadCase, str, int]:
    """One case on `engine` (resumed where its folder holds a checkpoint), retried on a
    blow-up (a particle wedged between roller and base at too coarse a step) from scratch at
    half the time step, in run_dir_dt2, _dt4, ..., BLOWUP_RETRIES times; then PointFailed,
    saying what happened at each step tried (at once for a run that failed otherwise).  A
    retry that trips again within a sphere diameter (the run's largest) of the roller position
    where the coarser step tripped is a jam, not a time-step problem: a finer step would only
    repeat it, so the ladder stops there (`is_repeat`).  progress_file: where the run's
    progress is written as it goes (RunProgress shows it), removed when the run ends.
    Returns (result, the case that ran, its folder, retries)."""
    errors, last = [], None
    for attempt in range(BLOWUP_RETRIES + 1):
        c = dict(case)
        c["time_step_safety"] = c.get("time_step_safety", SpreadCase.model_fields["time_step_safety"].default) \
            / 2 ** attempt
        ran = SpreadCase.build(**c)
        folder = str(run_dir) if attempt == 0 else f"{run_dir}_dt{2 ** attempt}"
        report = ProgressFile(progress_file, run_label(c), attempt) if progress_file else False
        try:
            return engine.run(ran, folder, resume=True, overwrite=True, progress=report), ran, folder, attempt
        except BlowUpError as exc:
            errors.append(f"at {ran.time_step_safety:g} x the Rayleigh step, {exc.allowed}")
            if last is not None and is_repeat(last, exc):
                raise PointFailed(f"jammed: the run tripped at the same roller position "
                                  f"(x = {exc.roller_x_m * 1e3:.4g} mm) at half the step, so a finer step would "
                                  "repeat it (a particle wedged by the roller, not a time-step problem): "
                                  + "; ".join(errors)) from None
            last = exc
        except RunFailed as exc:
            raise PointFailed(str(exc)) from None
        finally:
            if progress_file:
                Path(progress_file).unlink(missing_ok=True)
    raise PointFailed(f"blew up at every time step tried: {'; '.join(errors)}") from None


class ProgressFile:
    """A run's progress as a small JSON file ({run, attempt, step, steps}), rewritten at most
    every PROGRESS_EVERY_S: how a run on a Dask worker shows its steps to the study's console."""

    def __init__(self, path, run: str, attempt: int):
        self.path, self.run, self.attempt, self.last = Path(path), run, attempt, 0.0

    def __call__(self, step: int, steps: int) -> None:
        now = time.monotonic()
        if now - self.last >= PROGRESS_EVERY_S or step >= steps:
            self.last = now
            write_json(self.path, {"run": self.run, "attempt": self.attempt, "step": int(step), "steps": int(steps)})


#: how often a run rewrites its progress file, and how often the console reads them (s)
PROGRESS_EVERY_S = 2.0


class RunProgress:
    """One step bar per DEM run in progress, read from the runs' progress files in `folder`
    (ProgressFile) by a background thread while the sweep runs: `with RunProgress(folder): ...`."""

    def __init__(self, folder, enabled: bool = True):
        self.folder, self.enabled = Path(folder), enabled
        self.bars: dict[str, Any] = {}
        self.slots: dict[str, int] = {}     # the console line of each bar (0: the sweep's own)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def __enter__(self):
        if self.enabled:
            self._thread.start()
        return self

    def __exit__(self, *exc):
        if self._thread.is_alive():
            self._stop.set()
            self._thread.join()
        for bar in self.bars.values():
            bar.close()
        return False

    def _watch(self):
        while not self._stop.wait(PROGRESS_EVERY_S / 2):
            self.update()

    def update(self) -> None:
        """The bars as the progress files are now: new runs get a bar, ended runs lose theirs."""
        seen = set()
        for f in sorted(self.folder.glob(f"*{PROGRESS_SUFFIX}")):
            try:
                d = read_json(f)
            except Exception:       # being replaced right now, or gone: next time
                continue
            key = f.name
            seen.add(key)
            desc = d["run"] + ("" if not d.get("attempt") else f", retry {d['attempt']} at 1/{2 ** d['attempt']} step")
            bar = self.bars.get(key)
            if bar is not None and (bar.total != d["steps"] or bar.desc != desc):   # a retry: a new bar
                self.bars.pop(key).close()
                bar = None
            if bar is None:
                used = {self.slots[k] for k in self.bars}
                self.slots[key] = next(k for k in range(1, len(used) + 2) if k not in used)
                bar = self.bars[key] = tqdm(total=d["steps"], initial=d["step"], desc=desc, unit="step",
                                            leave=False, position=self.slots[key], mininterval=1.0,
                                            dynamic_ncols=True)
            bar.update(d["step"] - bar.n)       # the rate and the time left from the steps since
        for key in [k for k in self.bars if k not in seen]:
            self.bars.pop(key).close()


PROGRESS_SUFFIX = ".progress.json"


def run_label(case: dict) -> str:
    """A run as the console and the report name it: 'u 0.4 m/s, t 0.10 mm, seed 0'."""
    return (f"u {case['speed_m_s']:g} m/s, t {case['layer_thickness_m'] * 1e3:.2f} mm, "
            f"seed {case['seed']}")


def is_repeat(before: BlowUpError, now: BlowUpError) -> bool:
    """Whether two blow-ups of one case happened at one roller position: within the diameter of
    the run's largest sphere (a wedged particle trips where the roller meets it, whatever the step)."""
    if before.roller_x_m is None or now.roller_x_m is None:
        return False
    return abs(now.roller_x_m - before.roller_x_m) < max(before.diameter_m, now.diameter_m)


def as_layer_region(region: LayerRegion | dict | None) -> LayerRegion:
    """The study's region, or the given one validated (InputError naming the field)."""
    if region is None:
        return STUDY_LAYER_REGION
    if isinstance(region, LayerRegion):
        return region
    try:
        return LayerRegion(**dict(region))
    except ValidationError as exc:
        raise from_validation(exc, "layer_region.") from None


def check_layer_region(region: LayerRegion | dict | None, cases: list[dict]) -> LayerRegion:
    """The region, if it leaves something to measure on every run's spread: the roller's travel
    less the margin at its end and the run-in (at least the margin) at its start
    (layer.measured_span).  A run's spread is no longer than its travel, so this is checked
    before the first run, not found out after it."""
    region = as_layer_region(region)
    for travel in sorted({SpreadCase.build(**c).travel_m for c in cases}):
        x0, x1 = measured_span(0.0, travel, region.margin_fraction, region.run_in_m)
        if not x1 > x0:
            raise InputError("layer_region.run_in_m", region.run_in_m,
                             f"must be below {travel * (1 - region.margin_fraction):.4g} m: the roller travels "
                             f"{travel:.4g} m and the region ends {region.margin_fraction:g} of it before the end, "
                             "so this run-in leaves nothing to measure")
    return region


def layer_metrics(layer, material: str, region: LayerRegion | None = None) -> dict:
    """The layer-quality columns of a spreading.csv row, measured on `region` (default the study's)."""
    region = as_layer_region(region)
    d = analyze_layer(layer, load_material(material), margin_fraction=region.margin_fraction,
                      run_in_m=region.run_in_m).to_dict()
    surf = d["surface"]
    return {"density_mean_g_cm3": d["density_mean_g_cm3"], "density_sd_g_cm3": d["density_sd_g_cm3"],
            "packing_fraction": d["packing_fraction"], "surface_sq_um": surf["sq_um"],
            "bare_fraction": surf["bare_fraction"], "bare_patch_fraction": surf["bare_patch_fraction"],
            "region_margin_fraction": region.margin_fraction, "region_run_in_m": region.run_in_m,
            "analysis_version": LAYER_ANALYSIS_VERSION}


def current_row(row: dict, region: LayerRegion | None = None) -> dict:
    """A stored row with its layer metrics redone from layer.npz if an older analysis or
    another region made them.

    The DEM run is what is expensive and what the point store keeps; the analysis
    is cheap, so a changed analysis never reruns DEM.
    """
    region = as_layer_region(region)
    if (row.get("analysis_version") == LAYER_ANALYSIS_VERSION
            and row.get("region_margin_fraction") == region.margin_fraction
            and row.get("region_run_in_m") == region.run_in_m):
        return row
    run = Path(row["run_dir"])
    layer = ParticleState.load(run / "layer.npz")
    out = dict(row, **layer_metrics(layer, row["material"], region))
    if "time_step_s" not in out:   # rows stored before the column existed
        out["time_step_s"] = float(read_json(run / "summary.json")["time_step_s"])
    return out


def stored_row_check(root):
    """check(row, task) of a stored study row: the spreading.csv row (SpreadingRow) of the
    task's run, in a run folder of this study (a stored path or material is data: it never
    leads the tool to another file)."""
    root = Path(root).resolve()

    def check(row: dict, task: dict) -> None:
        r = spreading_rows([row])[0]
        c = task["case"]
        want = (str(c["material"]), c["speed_m_s"], c["layer_thickness_m"] * 1e3, c["seed"])
        got = (str(r["material"]), r["speed_m_s"], r["layer_thickness_mm"], r["seed"])
        if got[0] != want[0] or any(abs(float(a) - float(b)) > 1e-9 for a, b in zip(got[1:], want[1:])):
            raise ValueError(f"it holds the run {got}, not {want}")
        run = Path(str(row.get("run_dir", ""))).resolve()
        if root not in run.parents:
            raise ValueError(f"its run_dir {row.get('run_dir')!r} is not a run folder of this study")
    return check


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
    for c in study_cases(material, points, seeds, case, engine=engine, lammps=lammps):
        u, t, seed = c["speed_m_s"], c["layer_thickness_m"], c["seed"]
        task = {"case": c, "run_dir": str(inside(root, f"runs/{mat.key}_{point_label(u, t)}_s{seed}")), "threads": 1}
        if engine != BuiltinEngine.name:   # part of the point's hash: the engines' layers are stored apart
            task.update(engine=engine, lammps=dict(lammps or {}))
        tasks.append(task)
    return tasks


def study_shear_modulus(material: str, case: dict | None) -> float | None:
    """The shear modulus of the study's particles, in its runs and in its cup alike: the
    case's, else STUDY_SHEAR_MODULUS_PA where the material's own is stiffer (None: the
    material's own)."""
    g = (case or {}).get("shear_modulus_Pa")
    if g is None and dem.params.load_dem(material).shear_modulus_Pa > STUDY_SHEAR_MODULUS_PA:
        g = STUDY_SHEAR_MODULUS_PA
    return g


def study_fibre_coarse_grain(material: str, case: dict | None) -> float | None:
    """The coarse-graining of the study's fibres, in its runs and in its cup alike: the case's,
    else STUDY_FIBRE_COARSE_GRAIN (None: the material has no fibres)."""
    if not any(sp.get("shape") == "fibre" for sp in (load_material(material).dem or {}).get("species", [])):
        return None
    return (case or {}).get("fibre_coarse_grain", STUDY_FIBRE_COARSE_GRAIN)


def study_cases(material: str, points, seeds: int, case: dict | None, *, engine: str = "builtin",
                lammps: dict | None = None) -> list[dict]:
    """The SpreadCase (plain dict) of every point and seed, each validated and its cost (time
    steps) bounded before any run starts.  The user's case fields win; the study fills in its bed
    (STUDY_BED), a dosed pile and, for blends, the fibre coarse-graining.  On LAMMPS (`engine`)
    the steady pile is not filled in: it is built-in only, so LAMMPS spreads one heap."""
    eng = spread_engine(engine, lammps)
    base = dict(case or {})
    base.pop("seed", None)
    for k, v in STUDY_BED.items():
        if k == "steady_pile_m" and not eng.steady_pile:   # built-in only: LAMMPS spreads one heap
            continue
        base.setdefault(k, v)
    if (cg := study_fibre_coarse_grain(material, base)) is not None:
        base["fibre_coarse_grain"] = cg
    if not {"particles", "powder_mass_kg", "dose_factor"} & set(base):
        base["dose_factor"] = DEFAULT_DOSE_FACTOR
    if (g := study_shear_modulus(material, base)) is not None:
        base["shear_modulus_Pa"] = g
    material = str(material)
    cases = []
    for u, t in points:
        for s in range(int(seeds)):
            c = dict(base, material=material, speed_m_s=float(u), layer_thickness_m=float(t) * 1e-3, seed=int(s))
            try:
                eng.check(SpreadCase.build(**c))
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
    eng = spread_engine(engine, lammps)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS:
        raise InputError("--seeds", seeds, f"must be an integer in [1, {MAX_SEEDS}]")
    check_workers(workers)
    points = design_points(design, speeds_m_s, thicknesses_mm)
    make_criteria(criteria)
    if choose_speed_m_s is not None:
        speeds = sorted({u for u, _ in points})
        if not any(abs(float(choose_speed_m_s) - u) <= 1e-9 for u in speeds):
            raise InputError("choose_speed_m_s", choose_speed_m_s, f"must be one of the design's speeds {speeds}")
    study_cases(material, points, seeds, case, engine=engine, lammps=lammps)
    eng.ready()          # e.g. LAMMPS found: a clear message before any point starts
    return points


class SpreadingStudyRun(BaseModel):
    """The spreading study's result: the spreading.csv rows of the finished runs, the
    spreading window, the failed runs (failed_run records), the files written, the wall
    time and how many runs came from the store; rho_bulk,DEM (bulk_density, None when
    off), the METHOD 2.3 trends with their intervals and the optimal-thickness bootstrap
    (trends: pbfwindow.spreading.trends.TrendReport as plain data)."""

    rows: list[dict[str, Any]]
    window: SpreadingWindow
    failed: list[dict[str, Any]] = []
    files: dict[str, str] = {}
    wall_s: float
    reused: int = 0
    bulk_density: Optional[BulkDensityResult] = None
    trends: dict[str, Any] = {}
    seeds_per_point: dict[str, int] = {}


@run_scope()   # the folders it claims stay locked while it runs
def run_spreading_study(material: str = "peek", *, design: str = "both", seeds: int = 3,
                        speeds_m_s=None, thicknesses_mm=None, case: dict | None = None,
                        criteria: dict | None = None, choose_speed_m_s: float | None = None,
                        out_dir="spreading-out", scheduler: str | None = "local",
                        workers: int | None = None, progress: bool = True, engine: str = "builtin",
                        lammps: dict | None = None, overwrite: bool = False,
                        bulk_density_kg_m3: float | Literal["simulate"] | None = "simulate",
                        bulk_density_settings: dict | None = None,
                        target_halfwidth_g_cm3: float | None = None, max_seeds: int = 12,
                        bootstrap_resamples: int = 400,
                        layer_region: LayerRegion | dict | None = None) -> SpreadingStudyRun:
    """Run the study and write spreading.csv, the plots and spreading_window.json.

    engine "lammps" spreads every point on LAMMPS (`lammps`: ranks, launcher, executable,
    timeout_s); the built-in factory still makes and settles each pile.  out_dir belongs to
    one study (io.claim_out_dir): another study's results are refused unless `overwrite`,
    which clears them (the point store and the runs, each keyed by its case, stay).
    bulk_density_kg_m3: "simulate" (rho_bulk,DEM of the study's particles, cached in the
    study folder), a value, or None (off); every row then carries relative_density.
    target_halfwidth_g_cm3: seeds are added to each point (from `seeds` up to max_seeds)
    until the 95 % half-width of its mean density is <= this (None: `seeds` per point).
    layer_region: the central stable region every layer is measured on (LayerRegion
    fields; default STUDY_LAYER_REGION); spreading_profile_x.csv/.png show the packing
    along the whole spread, so that the run-in can be seen.
    """
    points = check_spreading_study(material, design=design, seeds=seeds, speeds_m_s=speeds_m_s,
                                   thicknesses_mm=thicknesses_mm, case=case, criteria=criteria,
                                   choose_speed_m_s=choose_speed_m_s, engine=engine, lammps=lammps,
                                   workers=workers)
    region = check_layer_region(layer_region, study_cases(material, points, 1, case, engine=engine))
    check_precision_options(bulk_density_kg_m3, target_halfwidth_g_cm3, max_seeds, bootstrap_resamples)
    mat = load_material(material)
    chash = case_hash({"cases": study_cases(material, points, seeds, case, engine=engine, lammps=lammps), "criteria": criteria,
                       "choose_speed_m_s": choose_speed_m_s, "engine": engine, "lammps": lammps,
                       "bulk_density_kg_m3": bulk_density_kg_m3, "bulk_density_settings": bulk_density_settings,
                       "target_halfwidth_g_cm3": target_halfwidth_g_cm3, "max_seeds": max_seeds,
                       "layer_region": region.model_dump()})
    root, _ = claim_out_dir(out_dir, chash, overwrite=overwrite, results=STUDY_RESULTS,
                            keep=("points", "runs", "bulk_density_*.json"), command="spreading-study")
    t0 = time.perf_counter()
    tasks = study_tasks(material, points, seeds, case, root, engine=engine, lammps=lammps)
    if progress:
        tqdm.write(study_plan(tasks, root, scheduler=scheduler, workers=workers))
    rows, failed, reused, counts = run_until_precise(
        lambda n: study_tasks(material, points, n, case, root, engine=engine, lammps=lammps), tasks, root,
        seeds=int(seeds), target_halfwidth_g_cm3=target_halfwidth_g_cm3, max_seeds=max_seeds,
        scheduler=scheduler, workers=workers, progress=progress, desc=f"spreading {mat.key}", region=region)
    if not rows:
        c, err = failed[0]["case"], failed[0]["error"]
        raise PointsFailed("spreading study", f"{len(failed)} of {len(failed)} runs",
                           f"every run failed; the first (u = {c['speed_m_s']:g} m/s, "
                           f"t = {c['layer_thickness_m'] * 1e3:g} mm, seed {c['seed']}): {err}")
    # the cup only scales the finished rows: poured after the runs, never for a study that failed
    bulk = study_bulk_density(material, root, bulk_density_kg_m3, case, bulk_density_settings, progress)
    rho_bulk = None if bulk_density_kg_m3 is None else (
        bulk.density_kg_m3 if bulk is not None else float(bulk_density_kg_m3))
    rows = with_relative_density(rows, rho_bulk)
    if rho_bulk is not None:
        criteria = {**(criteria.model_dump() if isinstance(criteria, BaseModel) else dict(criteria or {}))}
        criteria.setdefault("bulk_density_g_cm3", rho_bulk / 1000.0)
    cols = ROW_COLUMNS + (["relative_density"] if rho_bulk is not None else [])
    files = {"spreading_csv": str(write_csv(inside(root, "spreading.csv"), cols, [[r[c] for c in cols] for r in rows]))}
    profiles, depth = packing_profiles(rows, region)
    files["profile_csv"] = str(write_csv(inside(root, "spreading_profile_x.csv"), PROFILE_COLUMNS, profiles))
    files["profile_z_csv"] = str(write_csv(inside(root, "spreading_profile_z.csv"), PROFILE_Z_COLUMNS, depth))
    from .plots import plot_packing_along_x, plot_packing_in_depth, write_window_report   # matplotlib: when drawn
    files["profile_png"] = plot_packing_along_x(profiles, region, inside(root, "spreading_profile_x.png"))
    files["profile_z_png"] = plot_packing_in_depth(depth, inside(root, "spreading_profile_z.png"))
    files["failed_csv"] = str(write_csv(inside(root, "spreading_failed.csv"), FAILED_COLUMNS,
                                        [[f[c] for c in FAILED_COLUMNS] for f in failed]))
    key = rows[0]["material"]          # as the rows name it (a key or a TOML path): the study's material
    files.update(write_window_report(rows, root, criteria, speed_m_s=choose_speed_m_s,
                                     material_models={mat.key: mat, key: mat}, failed=failed))
    window = SpreadingWindow.model_validate(read_json(files["json"]))
    from .trend_plots import write_trend_report
    rep, tfiles = write_trend_report(rows, {key: window}, root, resamples=bootstrap_resamples,
                                     material_models={key: mat})
    trends = rep.model_dump()
    files.update(tfiles)
    if bulk is not None:
        files["bulk_density_json"] = str(bulk_density_path(root, mat.key))
        files["bulk_density_png"] = plot_packing_profile([bulk], inside(root, f"bulk_density_{mat.key}.png"))
    return SpreadingStudyRun(rows=rows, window=window, failed=failed, files=files,
                             wall_s=time.perf_counter() - t0, reused=reused, bulk_density=bulk, trends=trends,
                             seeds_per_point={point_label(*k): n for k, n in counts.items()})


def check_precision_options(bulk_density_kg_m3, target_halfwidth_g_cm3, max_seeds, bootstrap_resamples) -> None:
    """The study's bulk-density, seeds-by-precision and bootstrap options, checked up front."""
    if bulk_density_kg_m3 not in (None, "simulate"):
        try:
            ok = float(bulk_density_kg_m3) > 0 and float(bulk_density_kg_m3) < 1e5
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError("bulk_density_kg_m3", bulk_density_kg_m3, "must be 'simulate', a density in kg/m3 "
                                                                       "(0 .. 1e5) or None")
    if target_halfwidth_g_cm3 is not None:
        require_range("target_halfwidth_g_cm3", target_halfwidth_g_cm3, 1e-9, 10.0)
    if not (isinstance(max_seeds, int) and 2 <= max_seeds <= MAX_SEEDS):
        raise InputError("max_seeds", max_seeds, f"must be an integer in 2 .. {MAX_SEEDS}")
    if not (isinstance(bootstrap_resamples, int) and 10 <= bootstrap_resamples <= 100_000):
        raise InputError("bootstrap_resamples", bootstrap_resamples, "must be an integer in 10 .. 100000")


def point_label(speed_m_s: float, layer_thickness_m: float) -> str:
    """A design point in words for tables and folder names: u<m/s>_t<mm>."""
    return f"u{speed_m_s:g}_t{layer_thickness_m * 1e3:g}"


def _point_key(c: dict) -> tuple[float, float]:
    """A design point, as its runs' cases give it (SI floats, no round trip through text)."""
    return c["speed_m_s"], c["layer_thickness_m"]


#: pile spheres x planned time steps one DEM run gets through per core-second, the plan's
#: estimate: measured on the demo's t = 0.12 mm run (3968 spheres, 71 271 steps, 127 s on one
#: core of the project's shared 2-core machine, the other core busy, 2026-12-24)
PLAN_SPHERE_STEPS_PER_CORE_S = 2.2e6


def run_cost_s(case: dict) -> float:
    """The plan's estimate of one run's core-seconds: its planned time steps (all its passes) x its
    pile's spheres at PLAN_SPHERE_STEPS_PER_CORE_S (freezing makes a long bed cheaper than that)."""
    c = SpreadCase.build(**case)
    d = dem.params.load_dem(c.material, c.shear_modulus_Pa)
    psds = species_psds(c, d)
    steps = sum(phase_steps(c, planned_time_step(c, d, psds))) * c.layers   # every pass of a layer-index run
    return steps * pile_spheres(c, d, psds)[0] / PLAN_SPHERE_STEPS_PER_CORE_S


def _duration(s: float) -> str:
    return f"{s:.0f} s" if s < 90 else f"{s / 60:.1f} min" if s < 5400 else f"{s / 3600:.1f} h"


def study_plan(tasks: list[dict], root, *, scheduler, workers) -> str:
    """What the study is about to run and how long it should take, in one paragraph: the runs,
    those the store already holds, the DEM core time and the wall time on the workers (each
    run on one core, the longest first)."""
    store = inside(root, "points")
    key_root = str(store.resolve().parent)
    stored = sum((store / f"{point_key(t, key_root)}.json").is_file() for t in tasks)
    todo = [t for t in tasks if not (store / f"{point_key(t, key_root)}.json").is_file()]
    costs = sorted((run_cost_s(t["case"]) if t.get("engine", "builtin") == "builtin" else 0.0 for t in todo),
                   reverse=True)
    points = len({_point_key(t["case"]) for t in tasks})
    seeds = len({t["case"]["seed"] for t in tasks})
    head = (f"plan: {_count(len(tasks), 'DEM run')} ({_count(points, 'point')} x {_count(seeds, 'seed')})"
            + (f", {stored} already in the store" if stored else ""))
    if not todo:
        return head + ": nothing to run"
    if any(t.get("engine") == "lammps" for t in todo):
        return head + f": {len(todo)} to run on LAMMPS (no estimate)"
    n = (workers or os.cpu_count() or 1) if scheduler == "local" else 1 if scheduler is None else None
    text = f"{head}: about {_duration(sum(costs))} of DEM on one core"
    if n is not None:
        load = [0.0] * min(n, len(costs))
        for c in costs:                          # each run on the least loaded worker, longest first
            load[load.index(min(load))] += c
        text += f", ~{_duration(max(load))} on {_count(n, 'worker')}"
    return (text + f" (estimated from the planned steps and pile spheres at {PLAN_SPHERE_STEPS_PER_CORE_S:.2g} "
            "sphere-steps per core-second, measured on PEEK; a run that blows up is retried at 1/2 and 1/4 "
            "of the step, up to 7x its cost)")


def _count(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def failed_run(case: dict, error: str) -> dict:
    """The record of a failed run (spreading_failed.csv, the report's table): its point, seed,
    name and what happened, with its whole case."""
    return {"material": case["material"], "speed_m_s": case["speed_m_s"],
            "layer_thickness_mm": case["layer_thickness_m"] * 1e3, "seed": case["seed"],
            "run": run_label(case), "error": error, "case": case}


FAILED_COLUMNS = ["material", "speed_m_s", "layer_thickness_mm", "seed", "error"]




def run_until_precise(make_tasks, tasks: list[dict], root, *, seeds: int, target_halfwidth_g_cm3: float | None,
                      max_seeds: int, scheduler, workers, progress, desc,
                      region: LayerRegion | None = None) -> tuple[list, list, int, dict]:
    """Run the tasks; with a target, add seeds to the points whose mean density's 95 %
    half-width is above it (stats.seeds_to_add, batch by batch) until none is, or the cap.

    make_tasks(n): the tasks of every point with seeds 0..n-1; a point runs the first
    counts[point] of them.  Finished runs come from the point store, so a round only runs
    the new seeds.  Returns (rows, failed, reused, seeds per point)."""
    counts = {_point_key(t["case"]): seeds for t in tasks}
    reused = None                      # runs the first round found in the store
    while True:
        todo = [t for t in tasks if t["case"]["seed"] < counts[_point_key(t["case"])]]
        with RunProgress(inside(root, "runs"), enabled=progress):
            out = run_points(spread_and_analyze, todo, inside(root, "points"), scheduler=scheduler,
                             workers=workers, progress=progress, desc=desc, check=stored_row_check(root),
                             label=lambda t: run_label(t["case"]))
        reused = out.reused if reused is None else reused
        ran = [(t, current_row(r, region)) for t, r in zip(todo, out.results) if r is not None]
        rows = [r for _, r in ran]
        failed = [failed_run(t["case"], e) for t, e in out.failed]
        if target_halfwidth_g_cm3 is None:
            return rows, failed, reused, counts
        more = {}
        for k, n in counts.items():
            vals = [r["density_mean_g_cm3"] for t, r in ran if _point_key(t["case"]) == k]
            if len(vals) < n:          # a failed run: no more seeds for this point
                continue
            add = seeds_to_add(vals, target_halfwidth_g_cm3, min_seeds=max(2, min(seeds, max_seeds)),
                               max_seeds=max_seeds)
            if add:
                more[k] = n + add
        if not more:
            return rows, failed, reused, counts
        counts.update(more)
        tasks = make_tasks(max(counts.values()))


PROFILE_COLUMNS = ["material", "speed_m_s", "layer_thickness_mm", "seed", "x_min_mm", "x_max_mm",
                   "packing_fraction"]
PROFILE_Z_COLUMNS = ["material", "speed_m_s", "layer_thickness_mm", "seed", "z_min_um", "z_max_um",
                     "packing_fraction"]


def packing_profiles(rows: list[dict], region: LayerRegion | None = None, bins: int = PROFILE_BINS,
                     slices: int = PROFILE_Z_SLICES) -> tuple[list[list], list[list]]:
    """Rows of spreading_profile_x.csv and spreading_profile_z.csv from each run's layer.npz:
    its packing in `bins` slices along the spread (layer.packing_profile, whole spread), and
    in `slices` slices of depth over the measured region (layer.packing_profile_z; heights
    above the layer's base): where the layer is stable, and where in depth it is dense."""
    region = as_layer_region(region)
    along, depth = [], []
    for r in rows:
        layer = ParticleState.load(Path(r["run_dir"]) / "layer.npz")
        mat = load_material(r["material"])
        key = [r["material"], r["speed_m_s"], r["layer_thickness_mm"], r["seed"]]
        edges, phi = packing_profile(layer, mat, bins)
        along += [key + [edges[k] * 1e3, edges[k + 1] * 1e3, float(phi[k])] for k in range(len(phi))]
        z, phi = packing_profile_z(layer, mat, slices=slices, margin_fraction=region.margin_fraction,
                                   run_in_m=region.run_in_m)
        depth += [key + [(z[k] - z[0]) * 1e6, (z[k + 1] - z[0]) * 1e6, float(phi[k])] for k in range(len(phi))]
    return along, depth


def with_relative_density(rows: list[dict], bulk_density_kg_m3: float | None) -> list[dict]:
    """Rows with relative_density = layer density / rho_bulk,DEM (unchanged when None)."""
    if bulk_density_kg_m3 is None:
        return rows
    g_cm3 = bulk_density_kg_m3 / 1000.0
    return [dict(r, relative_density=r["density_mean_g_cm3"] / g_cm3) for r in rows]


def bulk_density_path(root, key: str) -> Path:
    return inside(root, f"bulk_density_{key}.json")


def study_bulk_density(material: str, root, bulk_density_kg_m3, case: dict | None, settings: dict | None,
                       progress: bool) -> BulkDensityResult | None:
    """rho_bulk,DEM of the study's particles, simulated once per material and cached in the
    study folder (bulk_density_<key>.json; redone when its settings change).  None unless
    bulk_density_kg_m3 == "simulate".  The particle model follows the study's case: PSD
    truncation, shear modulus and the blends' fibre coarse-graining."""
    if bulk_density_kg_m3 != "simulate":
        if bulk_density_kg_m3 is not None and not float(bulk_density_kg_m3) > 0:
            raise InputError("bulk_density_kg_m3", bulk_density_kg_m3, "must be 'simulate', a density > 0 or None")
        return None
    mat = load_material(material)
    c = dict(case or {})
    st = dict(settings or {})
    for k in ("psd_truncation", "time_step_safety", "pair_scales"):
        if k in c:
            st.setdefault(k, c[k])
    # the runs' contact law (a case may still name its rolling model by the old key)
    st.setdefault("contact", SpreadCase.build(**{k: c[k] for k in ("contact", "rolling_model") if k in c}).contact)
    st.setdefault("shear_modulus_Pa", study_shear_modulus(material, c))
    if (cg := study_fibre_coarse_grain(material, c)) is not None:
        st.setdefault("fibre_coarse_grain", cg)
    st = BulkDensitySettings.build(st)
    path = bulk_density_path(root, mat.key)
    if path.is_file():
        try:
            old = BulkDensityResult.model_validate(read_json(path))
            if old.settings == st and old.material == mat.key:
                return old
        except Exception:                   # a stale or foreign file: measure again
            pass
    res = simulated_bulk_density(material, seed=0, settings=st, progress=progress)
    write_json(path, res)
    return res
