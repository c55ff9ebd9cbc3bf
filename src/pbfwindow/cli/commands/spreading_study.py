"""`pbfwindow spreading-study`: roller speed x layer thickness with seeds -> spreading window."""

from __future__ import annotations

from ...io import read_json, read_toml
from ...spreading.powder_calibration import apply_powder_calibration
from ...limits import MAX_SEEDS
from ...schema import arg_int, arg_layer_thickness_mm, arg_number
from ...spreading.study import run_spreading_study
from ...errors import InputError
from ._common import (add_verbose, check_workers_flag, named_by_flag, print_bulk_density, print_failed_runs,
                      print_files, print_spreading_window, print_trends, scheduler_arg, workers_arg)

NAME = "spreading-study"
HELP = "run the spreading design (METHOD 2.2) and derive the spreading window and optimal thickness"
ORDER = 15


def add_arguments(p):
    p.add_argument("--material", default="peek", help="peek, peek-cf30, peek-cf50 or a TOML file")
    p.add_argument("--design", default="both", choices=["speed", "thickness", "both", "grid"],
                   help="speed study at t = 0.12 mm, thickness study at u = 0.2 m/s, both, or the full grid")
    p.add_argument("--seeds", type=arg_int(ge=1, le=MAX_SEEDS), default=3, help="seeds per point (default 3)")
    p.add_argument("--speeds-m-s", type=arg_number(gt=0), nargs="+", help="override the speeds")
    p.add_argument("--thicknesses-mm", type=arg_layer_thickness_mm(), nargs="+", help="override the thicknesses")
    p.add_argument("--case", metavar="FILE.toml", help="spreading case defaults (bed, particles, ...)")
    p.add_argument("--particles", type=arg_int(ge=1, le=5_000_000), help="pile particles per run")
    p.add_argument("--bed-length-mm", type=arg_number(gt=0), help="bed length (default: the study bed's 1.2)")
    p.add_argument("--bed-width-mm", type=arg_number(gt=0), help="periodic bed width (default: the study bed's 0.3)")
    p.add_argument("--scheduler", default="local", type=scheduler_arg,
                   help="'local' (a Dask LocalCluster, default), 'none' (in this process) or an address")
    p.add_argument("--workers", type=workers_arg, default=None,
                   help="LocalCluster workers (default: cores)")
    p.add_argument("--bulk-density", default="simulate", metavar="simulate|off|KG_M3",
                   help="rho_bulk,DEM for the relative densities: simulate it (default, cached in --out), "
                        "'off', or a value in kg/m3")
    p.add_argument("--target-halfwidth-g-cm3", type=arg_number(gt=0), default=None,
                   help="add seeds to a point until the 95 %% half-width of its mean density is <= this")
    p.add_argument("--max-seeds", type=arg_int(ge=2, le=MAX_SEEDS), default=12,
                   help="cap of seeds per point with --target-halfwidth-g-cm3")
    p.add_argument("--run-in-mm", type=arg_number(ge=0), default=None,
                   help="measure every layer from this far along the spread on (the roller's run-in; "
                        "default: the study's region, see spreading_profile_x.png)")
    p.add_argument("--out", default="spreading-out", metavar="DIR",
                   help="output folder: spreading.csv, the window, trends and plots (default spreading-out)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another case in --out (default: refuse them)")
    add_powder_calibration(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_verbose(p)


def add_powder_calibration(p):
    """--powder-calibration, read by case_overrides."""
    p.add_argument("--powder-calibration", metavar="powder_calibration.json", default=None,
                   help="spread the calibrated powder (`pbfwindow calibrate-powder`): its law, shear modulus and "
                        "pair scales replace the case's")


def case_overrides(args) -> dict:
    case = read_toml(args.case, "--case") if args.case else {}
    if args.particles is not None:
        case["particles"] = args.particles
    if args.bed_length_mm is not None:
        case["bed_length_m"] = args.bed_length_mm * 1e-3
    if args.bed_width_mm is not None:
        case["bed_width_m"] = args.bed_width_mm * 1e-3
    if args.powder_calibration:
        case = apply_powder_calibration(case, read_json(args.powder_calibration, "--powder-calibration"),
                                        args.material, "--powder-calibration")
    return case


def bulk_density_arg(text: str):
    """--bulk-density: 'simulate', 'off' (None) or a density in kg/m3."""
    if text in ("simulate", "off"):
        return None if text == "off" else text
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not v > 0:
        raise InputError("--bulk-density", text, "must be 'simulate', 'off' or a density in kg/m3 > 0")
    return v


def run(args) -> int:
    check_workers_flag(args)
    sched = None if args.scheduler == "none" else args.scheduler
    with named_by_flag("layer_region.run_in_m", "--run-in-mm", args.run_in_mm):
        res = run_spreading_study(
            args.material, design=args.design, seeds=args.seeds, speeds_m_s=args.speeds_m_s,
            thicknesses_mm=args.thicknesses_mm, case=case_overrides(args), out_dir=args.out, scheduler=sched,
            workers=args.workers, progress=not args.quiet, overwrite=args.overwrite,
            bulk_density_kg_m3=bulk_density_arg(args.bulk_density), target_halfwidth_g_cm3=args.target_halfwidth_g_cm3,
            max_seeds=args.max_seeds,
            layer_region=None if args.run_in_mm is None else {"run_in_m": args.run_in_mm * 1e-3})
    print(f"{len(res.rows)} runs in {res.wall_s:.0f} s ({res.reused} reused, {len(res.failed)} failed)")
    if res.bulk_density is not None:
        print_bulk_density(res.bulk_density)
    print_spreading_window(res.window)
    print_trends(res.trends)
    print_files(res.files)
    print_failed_runs(res.failed, len(res.rows) + len(res.failed))
    return 0
