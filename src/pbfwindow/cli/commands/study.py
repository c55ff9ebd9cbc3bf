"""`pbfwindow study CASE.toml`: spreading -> optimal layer -> sintering -> window, one report."""

from __future__ import annotations

from pathlib import Path

from ...errors import InputError
from ...schema import arg_int
from ...sintering.window import LaserWindow
from ...study.study import StudyCase, run_study
from ._common import RANKS_MAX, add_verbose, check_workers_flag, print_failed_runs, print_window, scheduler_arg, workers_arg

NAME = "study"
HELP = "run the whole method from a TOML case and write report.html + study.json"
ORDER = 10


def add_arguments(p):
    p.add_argument("case", nargs="?", metavar="CASE.toml", help="study case (default: all defaults, PEEK)")
    p.add_argument("--scheduler", default="local", type=scheduler_arg,
                   help="'local' (Dask LocalCluster, default), 'none' or a scheduler address")
    p.add_argument("--workers", type=workers_arg, default=None,
                   help="Dask workers of the local cluster, one DEM run each (default: one per core)")
    p.add_argument("--out", default="study-out", metavar="DIR",
                   help="output folder: report.html, study.json and every stage's results (default study-out)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another case in --out (default: refuse them)")
    p.add_argument("--heterogeneous", action="store_true",
                   help="also sinter the optimal and a poor spread layer (the least dense rejected one) mapped onto "
                        "the thermal mesh, windows side by side (same as [sintering] heterogeneous = true)")
    p.add_argument("--engine", choices=["builtin", "lammps"], default=None,
                   help="DEM engine of the spreading stage (default: the case's, builtin)")
    p.add_argument("--ranks", type=arg_int(ge=1, le=RANKS_MAX), default=None,
                   help="MPI ranks per LAMMPS run (with --engine lammps)")
    p.add_argument("--launcher", default=None, help="LAMMPS launcher, e.g. 'mpirun -np {ranks}'")
    p.add_argument("--lammps", metavar="EXE", default=None, help="LAMMPS executable")
    p.add_argument("--powder-calibration", metavar="powder_calibration.json", default=None,
                   help="spread the calibrated powder (`pbfwindow calibrate-powder`; same as [spreading] "
                        "powder_calibration)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_verbose(p)


def run(args) -> int:
    check_workers_flag(args)
    case = StudyCase.from_toml(args.case) if args.case else StudyCase()
    sp = case.spreading
    if (args.engine or sp.engine) != "lammps":
        for flag, v in (("--ranks", args.ranks), ("--launcher", args.launcher), ("--lammps", args.lammps)):
            if v is not None:
                raise InputError(flag, v, "is a flag of the LAMMPS engine: add --engine lammps (or engine = "
                                          "\"lammps\" in the case), or leave it out for the built-in engine")
    lmp = dict(sp.lammps, **{k: v for k, v in (("ranks", args.ranks), ("launcher", args.launcher),
                                                 ("executable", args.lammps)) if v is not None})
    case = case.model_copy(update={"spreading": sp.model_copy(update={
        "engine": args.engine or sp.engine, "lammps": lmp,
        "powder_calibration": args.powder_calibration or sp.powder_calibration})})
    if args.heterogeneous:
        case = case.model_copy(update={"sintering": case.sintering.model_copy(update={"heterogeneous": True})})
    study = run_study(case, args.out, scheduler=None if args.scheduler == "none" else args.scheduler,
                      workers=args.workers, progress=not args.quiet, overwrite=args.overwrite)
    print_study(study)
    return 0


def print_study(study):
    t, pf = study["layer_thickness_mm"], study["packing_fraction"]
    if pf is None:
        print(f"no acceptable layer in stage 1: stage 2 ran at the fallback thickness {t:g} mm "
              "on the tap-density powder")
    else:
        print(f"optimal layer thickness {t:g} mm, packing fraction {pf:.3f}")
    for name, s2 in study["sintering"].items():
        print(f"--- sintering with {name} porosity {s2['porosity']:.3f}")
        if "window" in s2:
            print_window(LaserWindow.model_validate(s2["window"]))
        else:
            print("  ", s2["error"])
    for name, h in study.get("heterogeneous", {}).items():
        lay = h["layer"]
        print(f"--- sintering on the mapped {name} layer (u = {lay['speed_m_s']:g} m/s, "
              f"t = {lay['layer_thickness_mm']:g} mm, packing {lay['packing_fraction']:.3f}: "
              f"{lay.get('picked', '')})")
        if "window" in h:
            print_window(LaserWindow.model_validate(h["window"]))
        else:
            print("  ", h["error"])
        hw = (h.get("homogeneous") or {}).get("window")
        if hw is not None:
            print(f"   (homogeneous bed of the same t and porosity: window E_P = "
                  f"{hw['bounds']['energy_density_min_J_mm2']:.5f} .. {hw['bounds']['energy_density_max_J_mm2']:.5f} J/mm2)")
    rec = study.get("recipe")
    if rec:
        head = "" if rec["found"] else (": nearest feasible" if rec["lines"] else ": nothing printable found")
        print(f"=== what to print{head} ({rec['reason']})")
        wide = max((len(line["item"]) for line in rec["lines"]), default=20)
        for line in rec["lines"]:
            print(f"  {line['item']:{wide}s} {line['value']:>8s} {line['unit']:5s}  {line['source']}")
    for n in study["notes"]:
        print("note:", n)
    sp = study["spreading"]
    print_failed_runs(sp.get("failed") or [], len(sp["rows"]) + len(sp.get("failed") or []))
    print_key_files(study)


def print_key_files(study):
    """Where the report and the files a user opens first are (relative to the study folder)."""
    report = Path(study["files"]["report_html"])
    root = report.parent
    print(f"results in {root}/:")
    for path, what in key_files(study):
        print(f"  {str(Path(path).relative_to(root)):38s} {what}")


def key_files(study) -> list[tuple[str, str]]:
    """(path, what it is) of the report and the files behind its main results."""
    files = [(study["files"]["report_html"], "the report: what to print, both stages, every figure (a browser)"),
             (study["files"]["study_json"], "every number of the study")]
    sp = study["spreading"]["files"]
    for key, what in (("spreading_csv", "one row per DEM run: density, SD, packing, Sq"),
                      ("failed_csv", "the DEM runs that failed, and why")):
        if key in sp and (key != "failed_csv" or study["spreading"].get("failed")):
            files.append((sp[key], what))
    rec = study.get("recipe") or {}
    bed = next((k for k in study["sintering"] if k.startswith("recipe_")), rec.get("bed"))
    s2 = study["sintering"].get(bed) or {}
    for key, what in (("window_png", f"the laser window the recipe comes from ({bed} bed)"),
                      ("melt_pools_csv", "its melt pools: w, d, T_max, HAZ per (P, v)")):
        if key in s2.get("files", {}):
            files.append((s2["files"][key], what))
    return files
