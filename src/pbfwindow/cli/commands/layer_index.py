"""`pbfwindow layer-index`: N layers spread onto each other, metrics per layer index over seeds."""

from __future__ import annotations

from ...limits import MAX_SEEDS
from ...schema import arg_int, arg_layer_thickness_mm, arg_number
from ...spreading.layer_index import MAX_LAYERS, run_layer_index_study
from ._common import (add_material, add_verbose, check_workers_flag, named_by_flag, print_files, scheduler_arg,
                      workers_arg)
from .spreading_study import add_powder_calibration, case_overrides

NAME = "layer-index"
HELP = "spread N layers onto each other at one point and measure each layer index (does the layer settle?)"
ORDER = 17


def add_arguments(p):
    add_material(p)
    p.add_argument("--speed-m-s", type=arg_number(gt=0), default=0.2, help="roller speed (default 0.2)")
    p.add_argument("--thickness-mm", type=arg_layer_thickness_mm(), default=0.12, help="layer thickness (default 0.12)")
    p.add_argument("--layers", type=arg_int(ge=2, le=MAX_LAYERS), default=6, help="layers per run (default 6)")
    p.add_argument("--seeds", type=arg_int(ge=2, le=MAX_SEEDS), default=3, help="seeds (default 3)")
    p.add_argument("--case", metavar="FILE.toml", help="spreading case fields over the study's bed and pile")
    p.add_argument("--particles", type=arg_int(ge=1, le=5_000_000), help="pile particles per pass")
    p.add_argument("--bed-length-mm", type=arg_number(gt=0), help="bed length (default: the study bed's 1.2)")
    p.add_argument("--bed-width-mm", type=arg_number(gt=0), help="periodic bed width (default: the study bed's 0.3)")
    p.add_argument("--run-in-mm", type=arg_number(ge=0), default=None,
                   help="measure every layer from this far along the spread on (default: the study's region)")
    p.add_argument("--scheduler", default="local", type=scheduler_arg,
                   help="'local' (a Dask LocalCluster, default), 'none' (in this process) or an address")
    p.add_argument("--workers", type=workers_arg, default=None,
                   help="LocalCluster workers (default: cores)")
    p.add_argument("--out", default="layer-index-out", metavar="DIR", help="output folder (default layer-index-out)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another case in --out (default: refuse them)")
    add_powder_calibration(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_verbose(p)


def run(args) -> int:
    check_workers_flag(args)
    with named_by_flag("layer_region.run_in_m", "--run-in-mm", args.run_in_mm):
        res = run_layer_index_study(
            args.material, speed_m_s=args.speed_m_s, layer_thickness_mm=args.thickness_mm, layers=args.layers,
            seeds=args.seeds, case=case_overrides(args), out_dir=args.out,
            scheduler=None if args.scheduler == "none" else args.scheduler, workers=args.workers,
            progress=not args.quiet, overwrite=args.overwrite,
            layer_region=None if args.run_in_mm is None else {"run_in_m": args.run_in_mm * 1e-3})
    print("layer | seeds | packing | density SD (g/cm3) | Sq (um) | bare patches")
    for lv in res.levels:
        m, h = lv.mean, lv.ci95
        print(f"{lv.layer_index:5d} | {lv.seeds:5d} | {m['packing_fraction']:.3f} ± {h['packing_fraction']:.3f} | "
              f"{m['density_sd_g_cm3']:.3f} ± {h['density_sd_g_cm3']:.3f} | "
              f"{m['surface_sq_um']:.1f} ± {h['surface_sq_um']:.1f} | {m['bare_patch_fraction']:.4f}")
    print(res.summary())
    for f in res.failed:
        print(f"  failed: seed {f['seed']}: {f['error']}")
    print_files(res.files)
    return 0
