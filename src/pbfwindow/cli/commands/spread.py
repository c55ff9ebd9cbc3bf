"""`pbfwindow spread`: one DEM roller-spreading run (pile, settle, spread, settle, layer)."""

from __future__ import annotations

import sys

from ...errors import InputError
from ...io import read_json
from ...schema import arg_int, arg_layer_thickness_mm, arg_number
from ...spreading.dem.case import SpreadCase
from ...spreading.dem.cost import check_spread_cost
from ...spreading.dem.scenario import spread_cost
from ...spreading.engines import spread_engine
from ...spreading.layer import covered_fraction
from ...spreading.powder_calibration import apply_powder_calibration
from ._common import RANKS_MAX

NAME = "spread"
HELP = "spread one powder layer with the DEM engine (factory, settle, spread, settle)"
ORDER = 10
RESUME_HINT = "run the same command again with --resume to continue from the checkpoint"

# flag -> (case field, factor to SI)
_FLAGS = {
    "material": ("material", None),
    "layer_thickness_mm": ("layer_thickness_m", 1e-3),
    "speed_m_s": ("speed_m_s", 1.0),
    "omega_rad_s": ("omega_rad_s", 1.0),
    "roller_diameter_mm": ("roller_diameter_m", 1e-3),
    "bed_length_mm": ("bed_length_m", 1e-3),
    "bed_width_mm": ("bed_width_m", 1e-3),
    "particles": ("particles", None),
    "powder_mass_g": ("powder_mass_kg", 1e-3),
    "seed": ("seed", None),
    "max_steps": ("max_steps", None),
    "base": ("base", None),
    "time_step_s": ("time_step_s", 1.0),
    "shear_modulus_pa": ("shear_modulus_Pa", 1.0),
    "fibre_coarse_grain": ("fibre_coarse_grain", 1.0),
    "snapshots": ("snapshots", None),
}


def add_arguments(p):
    p.add_argument("--case", metavar="FILE", help="TOML case file (fields of SpreadCase, SI units)")
    p.add_argument("--material", help="peek, peek-cf30, peek-cf50 or a material TOML path")
    p.add_argument("--layer-thickness-mm", type=arg_layer_thickness_mm(), help="roller gap above the base (default 0.13)")
    p.add_argument("--speed-m-s", type=arg_number(gt=0), help="roller translation speed (default 0.2)")
    p.add_argument("--omega-rad-s", type=arg_number(), help="roller counter-rotation (default 5)")
    p.add_argument("--roller-diameter-mm", type=arg_number(gt=0), help="default 5")
    p.add_argument("--bed-length-mm", type=arg_number(gt=0), help="default 3")
    p.add_argument("--bed-width-mm", type=arg_number(gt=0), help="periodic width (default 0.5)")
    p.add_argument("--particles", type=arg_int(ge=1, le=5_000_000),
                   help="pile particles of the sphere species (default 3000)")
    p.add_argument("--powder-mass-g", type=arg_number(gt=0), help="pile mass instead of --particles")
    p.add_argument("--seed", type=arg_int(ge=0, le=2**32 - 1), help="random seed (default 0)")
    p.add_argument("--max-steps", type=arg_int(ge=1), help="stop after this many steps (benchmarks)")
    p.add_argument("--base", choices=["particles", "wall"], help="fixed particle base (default) or smooth wall")
    p.add_argument("--time-step-s", type=arg_number(gt=0), help="default: 0.2 x Rayleigh time of the smallest sphere")
    p.add_argument("--shear-modulus-pa", type=arg_number(gt=0), help="override the material's DEM shear modulus")
    p.add_argument("--fibre-coarse-grain", type=arg_number(), help="fibre coarse-graining factor (>= 1)")
    p.add_argument("--snapshots", type=arg_int(ge=0, le=10000), help="VTU snapshots during spreading (default 10)")
    p.add_argument("--powder-calibration", metavar="powder_calibration.json",
                   help="the calibrated powder (`pbfwindow calibrate-powder`): its law, shear modulus and pair "
                        "scales replace the case's")
    p.add_argument("--out", default="spread_out", metavar="DIR", help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another case in --out (default: refuse them)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--engine", choices=["builtin", "lammps"], default="builtin",
                   help="built-in DEM engine (default) or LAMMPS (MPI; `pip install pbfwindow[lammps]` "
                        "or Debian's lammps)")
    p.add_argument("--ranks", type=arg_int(ge=1, le=RANKS_MAX), default=None,
                   help="LAMMPS: MPI ranks (mpirun -np N; default 1)")
    p.add_argument("--launcher", help="LAMMPS: launcher command instead of mpirun, e.g. 'srun'")
    p.add_argument("--lammps", metavar="EXE", help="LAMMPS executable (default: $PBFWINDOW_LAMMPS or lmp on PATH)")
    p.add_argument("--write-only", action="store_true",
                   help="LAMMPS: only write the deck (for a cluster's batch system)")
    p.add_argument("--lammps-version", metavar="YYYY-MM-DD",
                   help="LAMMPS: release date of the cluster's LAMMPS, for --write-only without a local LAMMPS")


def case_from_args(args):
    kw = {}
    for flag, (fieldname, f) in _FLAGS.items():
        v = getattr(args, flag, None)
        if v is not None:
            kw[fieldname] = v * f if f is not None else v
    try:
        case = SpreadCase.from_toml(args.case, **kw) if args.case else SpreadCase.build(**kw)
    except InputError as exc:
        raise _as_flag(exc, args) from None
    if getattr(args, "powder_calibration", None):
        case = apply_powder_calibration(case, read_json(args.powder_calibration, "--powder-calibration"),
                                        what="--powder-calibration")
    return case


def _as_flag(exc: InputError, args) -> InputError:
    """A case field's error named after the flag that set it, with the flag's value."""
    for flag, (fieldname, f) in _FLAGS.items():
        if exc.field == fieldname and getattr(args, flag, None) is not None:
            unit = f" ({fieldname} in SI units)" if f not in (None, 1.0) else ""
            return InputError("--" + flag.replace("_", "-"), getattr(args, flag), exc.allowed + unit)
    return exc


#: the built-in engine's rate on the default run, one core (README: 912 s, 6.3e9 sphere-steps)
SPHERE_STEPS_PER_S = 6.9e6
#: flags of the LAMMPS engine only, with the value each has when not given
LAMMPS_FLAGS = {"ranks": None, "launcher": None, "lammps": None, "write_only": False, "lammps_version": None}


def check_flags(args) -> None:
    """Flags that contradict each other are refused, not silently resolved."""
    if args.particles is not None and args.powder_mass_g is not None:
        raise InputError("--particles", args.particles, "cannot be given with --powder-mass-g (both size the "
                                                        "pile): give one of them")
    if args.engine != "lammps":
        given = [f for f, unset in LAMMPS_FLAGS.items() if getattr(args, f) != unset]
        if given:
            flag = "--" + given[0].replace("_", "-")
            raise InputError(flag, getattr(args, given[0]), "is a flag of the LAMMPS engine: add --engine lammps, "
                                                            "or leave it out for the built-in engine")


def run(args) -> int:
    check_flags(args)
    case = case_from_args(args)
    cost = check_spread_cost(spread_cost(case))
    hours = cost.sphere_steps / SPHERE_STEPS_PER_S / 3600
    print(f"estimate: {cost.describe()} (~{hours:.2g} h on one core at {SPHERE_STEPS_PER_S:.2g} sphere-steps/s; "
          "bounds in pbfwindow.limits)", flush=True)
    options = {"ranks": args.ranks, "launcher": args.launcher, "executable": args.lammps,
               "write_only": args.write_only or None, "lammps_version": args.lammps_version}
    engine = spread_engine(args.engine, {k: v for k, v in options.items() if v is not None})
    engine.ready()
    res = engine.run(case, args.out, resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress)
    s = res.summary
    if s.get("written_only"):
        print(f"LAMMPS deck for {s['spheres']} spheres, {s['steps']} steps of {s['time_step_s']:.3g} s: {s['deck']}")
    else:
        who = f"LAMMPS {s['lammps_version']} on {s['ranks']} rank(s): " if engine.name == "lammps" else ""
        spheres = f" ({s['spheres']} spheres)" if "spheres" in s and engine.name != "lammps" else ""
        print(f"{who}{s['particles']} particles{spheres} + {s['base_particles']} base, {s['steps']} steps of "
              f"{s['time_step_s']:.3g} s, {s['wall_s']:.1f} s wall, {s['sphere_steps_per_s']:.3g} sphere-steps/s, "
              f"lost {s['particles_lost']}")
    print(f"results in {res.out_dir}")
    warn_if_short(res.layer, case)
    return 0


#: a layer covering less of the spread than this is warned about
MIN_COVERED_FRACTION = 0.9


def warn_if_short(layer, case) -> None:
    """Say so when the pile ran out of powder before the end of the spread (too few particles
    for the layer): the layer's stable region, and so every figure of it, is then shorter."""
    if layer is None or not layer.complete:      # a LAMMPS deck only written has no layer
        return
    covered = covered_fraction(layer, case.material)
    if covered < MIN_COVERED_FRACTION:
        travel = case.travel_m * 1e3
        print(f"warning: the layer covers only {covered * travel:.2f} mm of the {travel:g} mm spread "
              f"({100 * covered:.0f} %): the pile ran out of powder; give more (--particles, --powder-mass-g, "
              "or dose_factor in --case: 1.5 pours 1.5x the layer's powder at tap density)", file=sys.stderr)
