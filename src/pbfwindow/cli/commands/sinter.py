"""`pbfwindow sinter`: the (P, v) sweep, melt pools and the laser window."""

from __future__ import annotations

from ...coupling.mapping import sinter_on_layer
from ...schema import arg_number
from ...sintering.track import read_points, run_sinter
from ._common import add_material, add_sinter_options, print_window, sinter_inputs

NAME = "sinter"
HELP = "sweep laser power x scan speed, measure melt pools, derive the laser window"
ORDER = 20


def add_arguments(p):
    add_material(p)
    add_sinter_options(p)
    p.add_argument("--points", metavar="FILE.csv", help="points to run (columns power_W, speed_mm_s); "
                   "default: the 10 points of the reference study")
    p.add_argument("--mechanics", action="store_true",
                   help="also compute thermal stress and distortion of the contour and interior tracks "
                        "(von Mises vs yield, VTU in OUT/mechanics)")
    p.add_argument("--vtu", action="store_true", help="also write each track's fields as VTU for ParaView")
    p.add_argument("--layer", metavar="STATE.npz", default=None,
                   help="run on this spread layer (a `pbfwindow spread` particle state) mapped onto the "
                        "thermal mesh instead of the homogeneous bed; its layer thickness is used")
    p.add_argument("--smoothing-mm", type=arg_number(gt=0), default=None,
                   help="smoothing length of the layer mapping (default the layer's D50)")
    p.add_argument("--out", default="sinter-out", metavar="DIR", help="output folder (default sinter-out)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results of another case in --out (default: refuse them)")


def run(args) -> int:
    mat, s, machine = sinter_inputs(args)
    points = read_points(args.points) if args.points else None
    run = dict(points=points, settings=s, out_dir=args.out, machine=machine,
               scheduler=None if args.scheduler in (None, "none") else args.scheduler,
               vtu=args.vtu, progress=not args.quiet, mechanics=args.mechanics, overwrite=args.overwrite)
    if args.layer:
        res = sinter_on_layer(mat, args.layer, smoothing_m=None if args.smoothing_mm is None
                              else args.smoothing_mm * 1e-3, **run)
    else:
        res = run_sinter(mat, **run)
    print(f"{len(res.rows)} tracks in {res.wall_s:.1f} s"
          + (f" on the mapped layer {args.layer}" if args.layer else ""))
    print_window(res.window, res.files)
    for name, m in (res.window.mechanics or {}).items():
        print(f"{name} track after cooling: peak von Mises {m['max_von_mises_MPa']:.3g} MPa "
              f"({100 * m['yield_ratio']:.2g} % of yield), max distortion {m['max_distortion_um']:.3g} um")
    return 0
