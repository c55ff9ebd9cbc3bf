"""`pbfwindow calibrate`: fit the powder's attenuation (and absorptivity) to reference melt pools."""

from __future__ import annotations

from ...io import case_hash, claim_out_dir, inside, write_json
from ...materials import load_material
from ...schema import arg_number
from ...sintering.calibration import calibrate, read_reference
from ...sintering.track import SinteringSettings
from ._common import add_material

NAME = "calibrate"
HELP = "fit beta (and A) by least squares to reference melt pools; writes calibration.json"
ORDER = 30


def add_arguments(p):
    p.add_argument("--reference", required=True, metavar="FILE.csv",
                   help="columns power_W, speed_mm_s, width_mm, depth_mm, peak_temperature_C")
    add_material(p)
    p.add_argument("--fit-absorptivity", action="store_true", help="fit A as well as beta")
    p.add_argument("--layer-thickness-mm", type=arg_number(), default=0.13)
    p.add_argument("--mesh", default="reference", help="reference | converged | dx,dy,dz in mm")
    p.add_argument("--out", default="calibrate-out", metavar="DIR")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another case in --out (default: refuse them)")


def run(args) -> int:
    ref = read_reference(args.reference)
    s = SinteringSettings(layer_thickness_m=args.layer_thickness_mm * 1e-3, mesh=args.mesh)
    mat = load_material(args.material)
    # --out is checked (and owned) before the fit, which takes minutes
    chash = case_hash({"reference": ref, "material": mat, "settings": s, "fit_absorptivity": args.fit_absorptivity})
    root, _ = claim_out_dir(args.out, chash, overwrite=args.overwrite, results=("calibration.json",),
                            command="calibrate")
    cal = calibrate(ref, mat, fit_absorptivity=args.fit_absorptivity, settings=s)
    path = write_json(inside(root, "calibration.json"), cal)
    print(f"beta = {cal['attenuation_per_m']:.1f} 1/m (penetration {cal['penetration_depth_mm']:.4f} mm), "
          f"A = {cal['absorptivity']:.4f}, rms relative residual {100 * cal['rms_relative_residual']:.1f} %")
    for r in cal["rows"]:
        print(f"  P={r['power_W']:g} W v={r['speed_mm_s']:g} mm/s: w {r['width_mm']:.4f} ({r['width_ref_mm']}) "
              f"d {r['depth_mm']:.4f} ({r['depth_ref_mm']}) T {r['peak_temperature_C']:.1f} "
              f"({r['peak_temperature_ref_C']})")
    if cal["warning"]:
        print("warning:", cal["warning"])
    print(f"written: {path}")
    return 0
