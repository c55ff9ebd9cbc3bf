"""`pbfwindow bulk-density`: the simulated poured and tapped density of a material's DEM powder."""

from __future__ import annotations

from ...io import inside, out_dir, write_json
from ...limits import MAX_SEEDS
from ...schema import arg_int, arg_number
from ...spreading.bulk_density import DRAG_FREE_POUR, BulkDensitySettings, bulk_density_over_seeds, plot_packing_profile
from ...spreading.tap_density import TapSettings, plot_taps, tap_density_over_seeds, write_tap_csv
from ._common import add_material, print_bulk_density, print_files, print_tap_density

NAME = "bulk-density"
HELP = "fill a cup with the material's DEM particles, measure the poured density, tap it, measure the tapped density"
DESCRIPTION = ("Rain the material's DEM powder (same PSD and contact parameters as the spreading runs) gently "
               "through still air into a laterally periodic cup, let it settle, strike off and weigh it: the poured "
               "density. Then tap it (ISO 3953 / ASTM B527: 3 mm drops) until its density stops changing: the tapped "
               "density and the Hausner ratio. Writes bulk_density.json (poured), tap_density.json/.csv/.png "
               "(tapped) and the packing profile; compares with the measured tap density.")
ORDER = 16
_TAPS = TapSettings()


def add_arguments(p):
    add_material(p)
    p.add_argument("--seeds", type=arg_int(ge=1, le=MAX_SEEDS), default=1, help="independent cups (default 1)")
    p.add_argument("--shear-modulus-Pa", type=float, default=None, help="override the material's DEM shear modulus")
    p.add_argument("--fibre-coarse-grain", type=float, default=None,
                   help="fibre coarse-graining (default 1; the spreading study uses 3 for blends)")
    p.add_argument("--fill", choices=["air", "drop"], default="air",
                   help="air: each body arrives at the speed of its fall through still air, drag on in the cup "
                        "(default); drop: the drag-free 25 mm fall onto a sparse rain of issue 12")
    p.add_argument("--taps", type=arg_int(ge=1, le=5000), default=_TAPS.max_taps,
                   help=f"at most this many taps (default {_TAPS.max_taps}; the test stops once the mean density of "
                        f"the last {_TAPS.window_taps} taps is within {100 * _TAPS.tolerance:g} %% of the "
                        f"{_TAPS.window_taps} before)")
    p.add_argument("--tap-height-mm", type=arg_number(gt=0, le=50), default=_TAPS.tap_height_m * 1e3,
                   help=f"drop per tap (default {_TAPS.tap_height_m * 1e3:g}, ISO 3953)")
    p.add_argument("--no-taps", action="store_true", help="the poured density only")
    p.add_argument("--out", default="bulk-density-out", metavar="DIR", help="output folder (default bulk-density-out)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    settings = {k: v for k, v in (("shear_modulus_Pa", args.shear_modulus_Pa),
                                  ("fibre_coarse_grain", args.fibre_coarse_grain)) if v is not None}
    if args.fill == "drop":
        settings.update(DRAG_FREE_POUR)
    settings = BulkDensitySettings.build(settings)
    taps = TapSettings.build({"max_taps": args.taps, "tap_height_m": args.tap_height_mm * 1e-3})
    root = out_dir(args.out)
    if args.no_taps:
        summary = bulk_density_over_seeds(args.material, seeds=range(args.seeds), settings=settings,
                                          progress=not args.quiet)
        tapped = None
    else:
        tapped = tap_density_over_seeds(args.material, seeds=range(args.seeds), settings=settings, taps=taps,
                                        progress=not args.quiet)
        summary = tapped.poured
    files = {"json": str(write_json(inside(root, "bulk_density.json"), summary)),
             "profile_png": plot_packing_profile(summary.runs, inside(root, "bulk_density_profile.png"))}
    if tapped is not None:
        files.update(tap_json=str(write_json(inside(root, "tap_density.json"), tapped)),
                     tap_csv=write_tap_csv(tapped.runs, inside(root, "tap_density.csv")),
                     tap_png=plot_taps(tapped.runs, inside(root, "tap_density.png")))
    for r in summary.runs:
        print_bulk_density(r)
    if len(summary.runs) > 1:
        print(f"mean over {len(summary.runs)} seeds: {summary.density_g_cm3:.4f} g/cm3 "
              f"+- {summary.density_ci95_kg_m3 / 1000:.4f} (95 %)")
    if tapped is not None:
        print_tap_density(tapped)
    print_files(files)
    return 0
