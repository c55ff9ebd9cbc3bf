"""`pbfwindow calibrate-powder`: fit one DEM powder parameter to the material's tap density."""

from __future__ import annotations

from ...errors import InputError
from ...io import case_hash, claim_out_dir, inside, write_json
from ...limits import MAX_SEEDS
from ...schema import arg_int, arg_number
from ...spreading.bulk_density import DRAG_FREE_POUR
from ...spreading.dem.law import SLOTS
from ...spreading.powder_calibration import (DEFAULT_PARAMETER, EDEM_LAW, PARAMETERS, calibrate_powder,
                                             check_powder_calibration)
from ...spreading.study import STUDY_SHEAR_MODULUS_PA
from ...spreading.tap_density import TapSettings
from ._common import add_material, add_verbose, check_workers_flag, scheduler_arg, workers_arg

NAME = "calibrate-powder"
HELP = "fit one DEM powder parameter (default: the surface energy's multiplier) to the tap density"
DESCRIPTION = ("Calibrate stage 1 as stage 2 is calibrated: find the multiplier of one particle-particle pair "
               "coefficient (surface energy by default) at which the tapped DEM density (bulk-density's cup and taps, "
               "mean over the seeds) matches the material's tap density, by a monotone root find in its logarithm "
               "from the published value. Writes powder_calibration.json (the value, its uncertainty over the seeds, "
               "every evaluated point, the angle of repose it implies); each cup is stored as it finishes, so the "
               "same command resumes. Use the file with `spread/spreading-study/study --powder-calibration`.")
ORDER = 31
_TAPS = TapSettings()
_RESULTS = ("powder_calibration.json",)


def law_arg(text: str) -> dict:
    """--law slot=name,...: sub-models over EDEM's law (hertz, jkr_edem, viscoelastic, mindlin, edem)."""
    fields = EDEM_LAW.model_dump()
    for part in (p.strip() for p in text.split(",") if p.strip()):
        slot, _, name = part.partition("=")
        if slot.strip() not in SLOTS or not name.strip():
            raise InputError("--law", text, f"must be slot=name pairs, slots among {list(SLOTS)}")
        fields[slot.strip()] = name.strip()
    return fields


def add_arguments(p):
    add_material(p)
    p.add_argument("--parameter", default=DEFAULT_PARAMETER,
                   help=f"the multiplier fitted: {', '.join(sorted(PARAMETERS))} (default {DEFAULT_PARAMETER}; "
                        "particle-particle pairs only)")
    p.add_argument("--law", default="", metavar="SLOT=NAME,...",
                   help="contact sub-models over EDEM's conventions (default: " + "+".join(
                       getattr(EDEM_LAW, s) for s in SLOTS) + "), e.g. cohesion=jkr,rolling=constant for "
                                                             "the project's default law")
    p.add_argument("--shear-modulus-Pa", type=arg_number(gt=0), default=STUDY_SHEAR_MODULUS_PA,
                   help=f"particle shear modulus (default {STUDY_SHEAR_MODULUS_PA:g}, the study's)")
    p.add_argument("--fibre-coarse-grain", type=arg_number(ge=1, le=10), default=None,
                   help="fibre coarse-graining (default: the study's, 3 for a blend)")
    p.add_argument("--seeds", type=arg_int(ge=1, le=MAX_SEEDS), default=3, help="cups per point (default 3)")
    p.add_argument("--target-density-kg-m3", type=arg_number(gt=0), default=None,
                   help="tapped density to match (default: the material's tap density)")
    p.add_argument("--tolerance", type=arg_number(gt=0, lt=1), default=0.01,
                   help="stop within this fraction of the target (default 0.01)")
    p.add_argument("--max-evaluations", type=arg_int(ge=1, le=50), default=8,
                   help="evaluated points at most (default 8; each --seeds cups)")
    p.add_argument("--taps", type=arg_int(ge=1, le=5000), default=_TAPS.max_taps,
                   help=f"taps per cup at most (default {_TAPS.max_taps})")
    p.add_argument("--tap-height-mm", type=arg_number(gt=0, le=50), default=_TAPS.tap_height_m * 1e3,
                   help=f"drop per tap (default {_TAPS.tap_height_m * 1e3:g})")
    p.add_argument("--fill", choices=["air", "drop"], default="air", help="the cup's fill (see bulk-density)")
    p.add_argument("--cup-size-d50", type=arg_number(gt=0), nargs=3, default=None, metavar=("L", "W", "H"),
                   help="cup length, width and fill height in D50 (default 11 6.5 10)")
    p.add_argument("--no-repose", action="store_true", help="skip the angle of repose of the calibrated powder")
    p.add_argument("--scheduler", default="local", type=scheduler_arg,
                   help="'local' (a Dask LocalCluster, default), 'none' (in this process) or an address")
    p.add_argument("--workers", type=workers_arg, default=None, help="LocalCluster workers (default: cores)")
    p.add_argument("--out", default="calibrate-powder-out", metavar="DIR",
                   help="output folder: powder_calibration.json and the stored cups (default calibrate-powder-out)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another calibration in --out (its stored cups stay)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_verbose(p)


def run(args) -> int:
    check_workers_flag(args)
    cup = dict(DRAG_FREE_POUR) if args.fill == "drop" else {}
    if args.cup_size_d50:
        cup.update(zip(("cup_length_d50", "cup_width_d50", "fill_height_d50"), args.cup_size_d50))
    kw = dict(parameter=args.parameter, law=law_arg(args.law), shear_modulus_Pa=args.shear_modulus_Pa,
              fibre_coarse_grain=args.fibre_coarse_grain, seeds=list(range(args.seeds)),
              target_density_kg_m3=args.target_density_kg_m3, tolerance=args.tolerance,
              max_evaluations=args.max_evaluations, cup=cup,
              taps={"max_taps": args.taps, "tap_height_m": args.tap_height_mm * 1e-3})
    law, seeds, target, base, tp = check_powder_calibration(args.material, workers=args.workers, **kw)
    # --out is checked (and owned) before the first cup, which takes minutes
    chash = case_hash({"material": args.material, "cup": base, "taps": tp, "target": target, "seeds": seeds,
                       **{k: kw[k] for k in ("parameter", "tolerance", "max_evaluations")}, "repose": not args.no_repose})
    root, _ = claim_out_dir(args.out, chash, overwrite=args.overwrite, results=_RESULTS, keep=("points",),
                            command="calibrate-powder")
    cal = calibrate_powder(args.material, store_dir=inside(root, "points"),
                           scheduler=None if args.scheduler == "none" else args.scheduler, workers=args.workers,
                           repose=not args.no_repose, progress=not args.quiet, **kw)
    path = write_json(inside(root, "powder_calibration.json"), cal)
    for p in cal.evaluations:
        print(f"{cal.parameter} = {p.value:.4g}: tapped {p.tapped_density_kg_m3 / 1000:.4f} g/cm3 (poured "
              f"{p.poured_density_kg_m3 / 1000:.4f}), seeds " + ", ".join(
                  f"{s.tapped_density_kg_m3 / 1000:.4f}" for s in p.seeds))
    ci = "" if cal.value_ci95 is None else f" [{cal.value_ci95[0]:.4g}, {cal.value_ci95[1]:.4g}] (95 %)"
    state = "within" if cal.converged else "NOT within"
    print(f"{cal.material}: {cal.parameter} = {cal.value:.4g}{ci}: tapped DEM density "
          f"{cal.tapped_density_kg_m3 / 1000:.4f} g/cm3, {state} {100 * cal.tolerance_fraction:g} % of the target "
          f"{cal.target_density_kg_m3 / 1000:.4f} g/cm3; Hausner ratio {cal.hausner_ratio:.3f}"
          + ("" if cal.angle_of_repose_deg is None else f"; angle of repose {cal.angle_of_repose_deg:.1f} deg"))
    print(f"written: {path}")
    return 0
