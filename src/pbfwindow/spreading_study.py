"""The spreading study of METHOD 2.2: roller speed x layer thickness, several seeds.

Each (material, speed, thickness, seed) is one independent DEM spreading run
followed by the layer analysis; the runs go through `pbfwindow.sweep` (Dask
LocalCluster by default, one numba thread per worker, or an existing cluster),
each finished run is stored at once and a rerun resumes.  The rows feed the
spreading window (`pbfwindow.spreading_window`).
"""

from __future__ import annotations

import time

from .errors import InputError, require_range

#: METHOD 2.2: the reference design.
SPEEDS_M_S = (0.1, 0.2, 0.3, 0.4, 0.5)
THICKNESSES_MM = (0.10, 0.11, 0.12, 0.13, 0.14, 0.15)
SPEED_STUDY_THICKNESS_MM = 0.12
THICKNESS_STUDY_SPEED_M_S = 0.2

ROW_COLUMNS = ["material", "speed_m_s", "layer_thickness_mm", "seed", "density_mean_g_cm3",
               "density_sd_g_cm3", "packing_fraction", "surface_sq_um", "bare_fraction", "particles",
               "wall_s"]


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
    from .dem import SpreadCase, spread
    from .layer import analyze_layer
    from .materials import load_material
    if _in_dask_worker():  # one numba thread per Dask worker: workers = cores
        import numba
        numba.set_num_threads(max(1, int(task.get("threads", 1))))
    from .dem.engine import BlowUpError
    from .sweep import PointFailed
    case = SpreadCase.build(**task["case"])
    t0 = time.perf_counter()
    try:
        res = spread(case, task["run_dir"], resume=True, progress=False)
    except BlowUpError as exc:  # this point's run is unstable: report it, keep the others
        raise PointFailed(f"u = {case.speed_m_s} m/s, t = {case.layer_thickness_m * 1e3:g} mm, "
                          f"seed {case.seed}: {exc}") from None
    material = load_material(case.material)
    q = analyze_layer(res.layer, material)
    d = q.to_dict()
    surf = d["surface"]
    return {"material": case.material, "speed_m_s": case.speed_m_s,
            "layer_thickness_mm": case.layer_thickness_m * 1e3, "seed": case.seed,
            "density_mean_g_cm3": d["density_mean_g_cm3"], "density_sd_g_cm3": d["density_sd_g_cm3"],
            "packing_fraction": d["packing_fraction"], "surface_sq_um": surf["sq_um"],
            "bare_fraction": surf["bare_fraction"], "particles": int(res.summary["particles"]),
            "wall_s": time.perf_counter() - t0, "run_dir": str(task["run_dir"]),
            "particles_lost": int(res.summary.get("particles_lost", 0))}


def run_spreading_study(material: str = "peek", *, design: str = "thickness", seeds: int = 3,
                        speeds_m_s=None, thicknesses_mm=None, case: dict | None = None,
                        criteria: dict | None = None, choose_speed_m_s: float | None = None,
                        out_dir="spreading-out", scheduler: str | None = "local",
                        workers: int | None = None, progress: bool = True) -> dict:
    """Run the study and write spreading.csv, the plots and spreading_window.json."""
    from .dem import SpreadCase
    from .io import inside, out_dir as _out, write_csv
    from .materials import load_material
    from .spreading_window import write_window_report
    mat = load_material(material)
    if int(seeds) < 1:
        raise InputError("--seeds", seeds, "must be >= 1")
    pts = design_points(design, speeds_m_s, thicknesses_mm)
    root = _out(out_dir)
    base = dict(case or {})
    base.pop("seed", None)
    tasks = []
    for u, t in pts:
        for s in range(int(seeds)):
            c = dict(base, material=str(material), speed_m_s=float(u), layer_thickness_m=float(t) * 1e-3,
                     seed=int(s))
            SpreadCase.build(**c)  # validate every point before any run starts
            key = f"{mat.key}_u{u:g}_t{t:g}_s{s}"
            tasks.append({"case": c, "run_dir": str(inside(root, f"runs/{key}")), "threads": 1})
    from .sweep import run_points
    t0 = time.perf_counter()
    out = run_points(spread_and_analyze, tasks, inside(root, "points"), scheduler=scheduler,
                     workers=workers, progress=progress, desc=f"spreading {mat.key}")
    rows = [r for r in out.results if r is not None]
    failed = [{"case": t["case"], "error": e} for t, e in out.failed]
    files = {}
    if rows:
        files["spreading_csv"] = str(write_csv(inside(root, "spreading.csv"), ROW_COLUMNS,
                                               [[r[c] for c in ROW_COLUMNS] for r in rows]))
        files.update(write_window_report(rows, root, criteria, speed_m_s=choose_speed_m_s,
                                         material_models={mat.key: mat}))
        from .io import read_json
        window = read_json(files["json"])
    else:
        window = {"material": mat.key, "optimal_thickness_mm": None, "acceptable": [],
                  "reason": "every spreading run failed", "criteria": criteria or {}}
    return {"rows": rows, "window": window, "failed": failed, "files": files,
            "wall_s": time.perf_counter() - t0, "reused": out.reused}
